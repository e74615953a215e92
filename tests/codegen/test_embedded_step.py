"""The generated embedded controller step (codegen/embedded.py) against the Python controller's own sample."""

from __future__ import annotations

import subprocess

import numpy as np
import pytest

from tests.conftest import random_state
from usm_dyn.codegen.embedded import STATUS, HostStep, c_array, single_precision, write_controller
from usm_dyn.codegen.embedded_measure import deepest
from usm_dyn.errors import CodegenError
from usm_dyn.experiments.embedded import controller_step

#: On one worker, so that each step is generated and compiled once (the module's ``built``).
pytestmark = pytest.mark.xdist_group("embedded-steps")

#: (controller, outer loop, allocation): every motion law alone, both outer loops, the QP alone and inside one.
CASES = [
    ("id", None, "pinv"),
    ("aidc", None, "pinv"),
    ("aidc", None, "qp"),
    ("sta", None, "pinv"),
    ("nrac", None, "pinv"),
    ("aidc-full", None, "pinv"),
    ("aidc", "ic", "pinv"),
    ("sta", "fc", "qp"),
]


@pytest.fixture(scope="module")
def built(tmp_path_factory):
    """Each case's step, written once and compiled for the host (at -O1, as the suite's other builds)."""
    cache = {}

    def get(controller, outer, allocation, precision="double"):
        key = (controller, outer, allocation, precision)
        if key not in cache:
            step, x0 = controller_step(controller, outer, allocation=allocation)
            folder = tmp_path_factory.mktemp("step")
            write_controller(step, folder, precision, measure=False)
            cache[key] = step, x0, HostStep(folder, opt="-O1"), folder
        return cache[key]

    return get


def sample_points(step, x0, rng, count=4, scale=1.0):
    """Measurements near the start, perturbed controller states, references at 12 s
    (after the step of the reference, so that the filter moves)."""
    z0 = step.loop.initial_state(x0)
    s0 = step.initial_state(x0)
    for _ in range(count):
        x = random_state(step.loop.plant, rng, speed=0.3 * scale)
        x[: step.loop.plant.layout.nq] = x0[: step.loop.plant.layout.nq] + 0.05 * rng.normal(
            size=step.loop.plant.layout.nq
        )
        z = z0.copy()
        z[: x.size] = x
        if step.loop.outer is not None:
            z[
                step.loop.layout.size - step.loop.layout.n_actuators - 6 : step.loop.layout.size
                - step.loop.layout.n_actuators
            ] = rng.normal(size=6)
        state = s0 + 0.01 * scale * rng.normal(size=s0.size)
        yield step.measurement(z), step.reference(12.0), state


def relative_error(a, b):
    return np.abs(np.asarray(a) - np.asarray(b)).max() / max(np.abs(b).max(), 1.0)


@pytest.mark.parametrize("case", CASES, ids=["-".join(str(c) for c in case if c) for case in CASES])
def test_each_generated_step_equals_the_python_sample(built, case, rng):
    """The C step and ControllerStep.step (the sampled loop's own update) agree to 1e-9, input for input."""
    step, x0, host, _ = built(*case)
    params = step.packed_parameters()
    saturated = 0
    scale = 20.0 if step.qp else 1.0  # large errors: thrusts beyond the limits, so that the QP is solved
    for y, r, s in sample_points(step, x0, rng, scale=scale):
        expected = step.step(y, r, s)
        status, u_T, u_J, s_next = host(y, r, s, params)
        assert status == STATUS["OK"][0]
        assert relative_error(u_T, expected.u_T) < 1e-9
        assert relative_error(u_J, expected.u_J) < 1e-9
        assert relative_error(s_next, expected.state_next) < 1e-9
        assert not np.allclose(s_next, s)  # the states do move over the period
        if step.qp:
            act = step.loop.actuators
            saturated += np.any(np.isclose(u_T, act.thrust_max) | np.isclose(u_T, act.thrust_min))
    if step.qp:
        assert saturated >= 2, "the points must exercise the QP, not only the least-norm thrusts"


@pytest.mark.parametrize("case", [("aidc", None, "qp"), ("aidc", "ic", "pinv"), ("sta", "fc", "qp")], ids=str)
def test_the_generated_initial_state_equals_the_python_one(built, case, rng):
    """<step>_initial_state from a measurement equals ControllerStep.initial_state (the filter at
    the end-effector's pose from the controller's kinematics, the outer loop bumpless there)."""
    step, x0, host, _ = built(*case)
    for _ in range(3):
        x = random_state(step.loop.plant, rng, speed=0.2)
        z = step.loop.initial_state(x)
        status, state = host.initial_state(step.measurement(z))
        assert status == STATUS["OK"][0]
        assert relative_error(state, step.initial_state(x)) < 1e-9
    y = step.measurement(step.loop.initial_state(x0))
    y[0] = np.nan
    status, state = host.initial_state(y)
    assert status == STATUS["NONFINITE_INPUT"][0] and np.all(state == -7.0)


def test_a_non_finite_input_gives_a_status_and_leaves_the_outputs_untouched(built, rng):
    step, x0, host, _ = built("aidc", None, "qp")
    params = step.packed_parameters()
    y, r, s = next(sample_points(step, x0, rng))
    for which in range(4):
        args = [y.copy(), r.copy(), s.copy(), params.copy()]
        args[which][min(3, args[which].size - 1)] = np.nan if which % 2 or which == 3 else np.inf
        status, u_T, u_J, s_next = host(*args)
        assert status == STATUS["NONFINITE_INPUT"][0]
        assert np.all(u_T == -7.0) and np.all(u_J == -7.0) and np.all(s_next == -7.0)  # HostStep's fill
    bad = y.copy()
    bad[3:7] = 0.0  # a zero quaternion: every input finite, the normalised attitude not
    status, u_T, _, _ = host(bad, r, s, params)
    assert status == STATUS["NONFINITE_OUTPUT"][0] and np.all(u_T == -7.0)
    with pytest.raises(Exception, match="not finite"):
        step.step(np.full_like(y, np.nan), r, s)


STATIC_BUILD = r"""
#include <math.h>

#include "{name}.h"
#include "{name}_core.h"

/* Every buffer static, sized by the header alone; the values of the thesis's start. */
{data}
static {name}_real u_T[{P}_N_U_T], u_J[{P}_N_U_J], state_next[{P}_N_STATE];
static {name}_real work[{P}_WORK];

int main(void)
{{
    int sz_arg, sz_res, sz_iw, sz_w, i, n_out = 0;
    {name}_core_work(&sz_arg, &sz_res, &sz_iw, &sz_w);
    for (i = 0; i < {name}_core_n_out(); i++)
        n_out += {name}_core_sparsity_out(i)[0] * {name}_core_sparsity_out(i)[1];
    if ({name}_core_sparsity_in(0)[0] != {P}_N_MEASUREMENT) return 10;
    if ({name}_core_sparsity_in(1)[0] != {P}_N_REFERENCE) return 11;
    if ({name}_core_sparsity_in(2)[0] != {P}_N_STATE) return 12;
    if ({name}_core_sparsity_in(3)[0] != {P}_N_PARAMS) return 13;
    if (sz_iw != 0 || n_out + sz_w > {P}_WORK) return 14;
    if (sizeof measurement / sizeof measurement[0] != {P}_N_MEASUREMENT) return 16;
    return {name}(measurement, reference, state, params, u_T, u_J, state_next, work) == USM_STEP_OK ? 0 : 15;
}}
"""


def test_the_header_alone_sizes_static_buffers_in_a_pedantic_build(built, tmp_path):
    """The size macros equal the core's own queries (casadi's sz_* and sparsity), and a
    program with static buffers only compiles with -std=c99 -Wall -Wextra -Werror -pedantic."""
    step, x0, host, folder = built("aidc", None, "qp")
    m = host.manifest
    name = m["step"]
    z0 = step.loop.initial_state(x0)
    values = {
        "measurement": step.measurement(z0),
        "reference": step.reference(12.0),
        "state": step.initial_state(x0),
        "params": step.packed_parameters(),
    }
    data = "".join(c_array(k, v) for k, v in values.items())
    (tmp_path / "main.c").write_text(STATIC_BUILD.format(name=name, P=name.upper(), data=data))
    includes = [f"-I{folder / d}" for d in m["include_dirs"]]
    exe = tmp_path / "static_build"
    # The step's objects are HostStep's, built under the same flags; the program is compiled here.
    objects = sorted(str(p) for p in (folder / "build-host").glob("*.o"))
    cmd = ["cc", *m["recommended_cflags"], "-O1", *includes, str(tmp_path / "main.c"), *objects, "-o", str(exe), "-lm"]
    done = subprocess.run(cmd, capture_output=True, text=True)
    assert done.returncode == 0, done.stderr[-3000:]
    assert subprocess.run([str(exe)]).returncode == 0
    header = (folder / f"{name}.h").read_text()
    assert header.count(f"#ifndef {name.upper()}_H") == 1 and "DO NOT EDIT" in header


def test_regenerating_gives_the_same_files(tmp_path):
    step, _ = controller_step("nrac", "fc")
    a = write_controller(step, tmp_path / "a", measure=False)
    b = write_controller(step, tmp_path / "b", measure=False)
    assert a["files"] == b["files"]
    for rel in a["files"]:
        assert (tmp_path / "a" / rel).read_bytes() == (tmp_path / "b" / rel).read_bytes()


def test_single_precision_rewrites_literals_and_math_calls_only():
    src = "#define X 1.0\ncasadi_real a=2.5000000000000000e-01, b=sqrt(a)*3.;\nc=casadi_fabs(atan2(a,1e-3));\n"
    out = single_precision(src)
    assert "#define X 1.0\n" in out  # preprocessor lines are left alone
    assert "2.5000000000000000e-01f" in out and "sqrtf(a)*3.f" in out
    assert "casadi_fabs(atan2f(a,1e-3f))" in out


def test_stack_depth_follows_the_deepest_chain_and_refuses_unbounded_recursion():
    frames = {"step": 100, "core": 5000, "qp": 200, "daqp_a": 50, "daqp_b": 30}
    calls = {"step": {"core", "qp", "memcpy"}, "qp": {"daqp_a"}, "daqp_a": {"daqp_b"}, "daqp_b": {"daqp_a"}}
    total, external = deepest("step", frames, calls, recursion=("daqp_", 3))
    assert total == 5100 and external == {"memcpy"}
    # the QP's chain: 100 + 200 + three times (50 + 30) = 540
    assert deepest("qp", frames, calls, recursion=("daqp_", 3))[0] == 200 + 3 * 80
    with pytest.raises(CodegenError, match="recursion"):
        deepest("step", frames, calls)


def test_the_float_step_is_single_precision_on_a_single_precision_fpu(embedded_tools, tmp_path):
    """Built for a Cortex-M4F (single-precision FPU) under -Wdouble-promotion -Werror, the float
    step calls no software double routine (__aeabi_d*) and only the float math functions. (-O0:
    the calls are the same, the build is a fraction of -O2's.)"""
    step, _ = controller_step("aidc")
    m = write_controller(step, tmp_path, "float", measure=False)
    m4f = ["arm-none-eabi-gcc", "-mcpu=cortex-m4", "-mfpu=fpv4-sp-d16", "-mfloat-abi=hard", "-mthumb"]

    def calls(sources, flags=()):
        done = subprocess.run([*m4f, *flags, "-c", *sources], cwd=tmp_path, capture_output=True, text=True)
        assert done.returncode == 0, done.stderr[-2000:]
        objects = [str(tmp_path / (s.rsplit("/", 1)[-1][:-2] + ".o")) for s in sources]
        nm = subprocess.run(["arm-none-eabi-nm", "-u", *objects], capture_output=True, text=True).stdout
        return {line.split()[-1] for line in nm.splitlines() if line.strip().startswith("U ")}

    found = calls(m["c_sources"], [*m["recommended_cflags"], "-O0", "-Wdouble-promotion"])
    assert not {c for c in found if c.startswith("__aeabi_d")}
    assert {"sinf", "cosf"} <= found and not {"sin", "cos", "sqrt"} & found
    # The check can fail: one line of double arithmetic gives both kinds of call.
    (tmp_path / "double.c").write_text("#include <math.h>\ndouble f(double x) { return sin(x) * x; }\n")
    assert {"__aeabi_dmul", "sin"} <= calls(["double.c"], ["-O0"])


def test_usm_codegen_controller_writes_the_folder_and_refuses_what_it_cannot_mean(tmp_path, capsys):
    import usm_dyn.cli as cli

    out = tmp_path / "step"
    assert cli.main(["codegen", "--controller", "nrac", "--rate", "50", "--out", str(out)]) == 0
    header = (out / "usm_thesis_nrac_step.h").read_text()
    assert "#define USM_THESIS_NRAC_STEP_RATE_HZ 50.0" in header
    assert "STACK_BYTES_" in header and "DO NOT EDIT" in header
    assert "usm_thesis_nrac_step.h says" in capsys.readouterr().out
    for argv, message in (
        (["--controller", "nrac", "--out", str(tmp_path / "a")], "--rate"),
        (["--rate", "50", "--out", str(tmp_path / "b")], "give --controller"),
        (["--precision", "float", "--out", str(tmp_path / "c")], "give --controller"),
        (["--controller", "aidc", "--rate", "50", "--group", "model", "--out", str(tmp_path / "d")], "exclude"),
        (["--controller", "aidc", "--rate", "0", "--out", str(tmp_path / "e")], "control_rate"),
    ):
        assert cli.main(["codegen", *argv]) == 2
        assert message in capsys.readouterr().err

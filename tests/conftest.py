"""Shared fixtures. Every random draw comes from a seeded generator."""

from __future__ import annotations

import os

import numpy as np
import pinocchio as pin
import pytest

import usm_dyn
from usm_dyn import cli
from usm_dyn.controllers.loop.reference import ReferenceFilterGains
from usm_dyn.experiments.thesis_valve import ValveTask
from usm_dyn.plant import state

#: thesis-valve on a compressed timeline (tests/experiments/test_valve.py and others): the ramp from
#: 1 s to 5 s through a critically damped filter of 2 rad/s, FC's moment held for a shorter time at
#: a larger value, the valve stuck at 2 s; every other parameter spec §6's.
FAST_VALVE_TASK = ValveTask(
    ramp_start=1.0,
    ramp_end=5.0,
    reference_filter=ReferenceFilterGains(M_d=1.0, D_d=4.0, G_d=4.0),
    fc_peak_moment=30.0,
    fc_final_angle=0.3,
    fc_rise_start=1.0,
    fc_ramp_time=1.0,
    stuck_time=2.0,
)


@pytest.fixture(scope="session", autouse=True)
def isolated_codegen_cache(tmp_path_factory, worker_id):
    """Every compiled library of the session is built in a fresh folder, never
    in (or from) the user's cache: a stale or foreign entry cannot pass a test.
    The test workers of one session share it (each entry is built once, under
    its lock: :mod:`usm_dyn.codegen.compiler.cache`)."""
    base = tmp_path_factory.getbasetemp()
    path = (base if worker_id == "master" else base.parent) / "usm-dyn-cache"
    path.mkdir(exist_ok=True)
    # -O0: a third of -O1's compile time (the thesis's model: 2.5 s against 8.4 s), and the suite's
    # runs are short, so slower code costs less than the builds save (usm_dyn.codegen.compiler.cache.cflags).
    # The C harness test builds at -O2, where the optimiser's warnings are.
    settings = {"USM_DYN_CACHE": str(path), "USM_DYN_OPT": "-O0"}
    before = {k: os.environ.get(k) for k in settings}
    os.environ.update(settings)
    yield path
    for k, v in before.items():
        if v is None:
            os.environ.pop(k, None)
        else:
            os.environ[k] = v


@pytest.fixture(scope="session")
def thesis():
    return usm_dyn.load("thesis")


@pytest.fixture(scope="session")
def gripper():
    return usm_dyn.load("gripper")


@pytest.fixture
def rng():
    return np.random.default_rng(20180601)


def random_state(usm, rng, speed: float = 0.5) -> np.ndarray:
    """A random state of ``usm`` (:func:`usm_dyn.plant.state.random_state`)."""
    return state.random_state(usm.layout, rng, speed)


def advance(usm, x, direction, h):
    """``x`` with its configuration moved by ``h * direction`` (a generalized
    velocity) on the configuration manifold, with ``pin.integrate``."""
    L = usm.layout
    q_pin, v = L.to_pinocchio(x)
    q_new = pin.integrate(usm.pin_model, q_pin, h * np.asarray(direction))
    return L.from_pinocchio(q_new, v)


@pytest.fixture(scope="session")
def chromium():
    """Debian's headless Chromium, installed with apt-get when it is missing
    (as `.ci/run` does on CI); a test that needs it fails, not skips, without it."""
    import os
    import shutil
    import subprocess

    from usm_dyn.errors import ViewerError
    from usm_dyn.viewer.screenshot import find_chromium

    try:
        return find_chromium()
    except ViewerError:
        pass
    if shutil.which("apt-get") is None or os.geteuid() != 0:
        pytest.fail("no Chromium, and no root apt-get to install it: apt-get install chromium")
    env = {**os.environ, "DEBIAN_FRONTEND": "noninteractive"}
    install = ["apt-get", "install", "-y", "-q", "--no-install-recommends", "chromium"]
    if subprocess.run(install, env=env, capture_output=True).returncode != 0:
        subprocess.run(["apt-get", "update", "-q"], env=env, capture_output=True)
        done = subprocess.run(install, env=env, capture_output=True, text=True)
        if done.returncode != 0:
            pytest.fail(f"apt-get install chromium failed: {done.stderr.strip()[-500:]}")
    return find_chromium()


@pytest.fixture
def viewers():
    """Open meshcat servers through ``viewers(obj)``: every one is closed when
    the test ends, passed or failed."""
    opened = []

    def keep(viewer):
        opened.append(viewer)
        return viewer

    yield keep
    for viewer in opened:
        viewer.close()


def chromium_processes() -> list[int]:
    """Process ids whose command line holds our Chromium profile prefix."""
    from pathlib import Path

    pids = []
    for proc in Path("/proc").glob("[0-9]*"):
        try:
            if b"usm-chromium-" in (proc / "cmdline").read_bytes():
                pids.append(int(proc.name))
        except OSError:
            pass
    return pids


@pytest.fixture(scope="session")
def embedded_tools():
    """Debian's arm-none-eabi-gcc and qemu-system-arm, installed with the Makefile's
    ``embedded-tools`` target when missing (as `.ci/run` does); skipped, with the
    reason, only where they cannot be installed (no root, no apt-get)."""
    import shutil
    import subprocess
    from pathlib import Path

    def present():
        return shutil.which("arm-none-eabi-gcc") and shutil.which("qemu-system-arm")

    if not present():
        if shutil.which("apt-get") is None or os.geteuid() != 0:
            pytest.skip("the bare-metal example needs gcc-arm-none-eabi and qemu-system-arm (make embedded-tools)")
        root = Path(__file__).resolve().parent.parent
        done = subprocess.run(["make", "-C", str(root), "embedded-tools"], capture_output=True, text=True)
        if done.returncode != 0 or not present():
            pytest.skip(f"make embedded-tools could not install the tools: {done.stderr.strip()[-300:]}")
    return True


def one_error_line(capsys, argv, expected: str) -> str:
    """Run the CLI, which must fail with exit status 2 and one ``error:`` line containing ``expected``."""
    try:
        code = cli.main(argv)
    except SystemExit as exc:  # argparse's own errors
        code = exc.code
    err = capsys.readouterr().err.strip()
    assert code == 2, (argv, code, err)
    assert err.startswith("error: ") and "\n" not in err, err
    assert expected in err, err
    return err

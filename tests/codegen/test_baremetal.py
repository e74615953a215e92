"""The bare-metal example: the generated step in a fixed-rate loop on a Cortex-M7 under QEMU equals its host build."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np

from usm_dyn.experiments.embedded_check import compare, read_samples

EXAMPLE = Path(__file__).resolve().parents[2] / "codegen" / "example" / "baremetal"


def test_the_qemu_run_equals_the_host_build(embedded_tools, tmp_path):
    """30 samples of ID with the QP at 100 Hz from 9.8 s (the reference steps at 10 s, so
    that thrusts saturate and DAQP runs on the target), every status 0, agreement to 1e-9."""
    options = "--controller id --rate 100 --allocation qp --samples 30 --t-start 9.8 --no-stack"
    cmd = ["make", "-C", str(EXAMPLE), f"BUILD={tmp_path}", f"PYTHON={sys.executable}", f"STEP_OPTIONS={options}"]
    cmd.append("OPT=-O0")  # a third of -O2's compile time; the check is QEMU against the host, not speed
    done = subprocess.run(cmd, capture_output=True, text=True, timeout=900)
    assert done.returncode == 0, done.stdout[-2000:] + done.stderr[-2000:]
    step = tmp_path / "step"
    assert compare(step, tmp_path / "qemu.bin", tmp_path / "host.bin") < 1e-9
    target = read_samples(step, tmp_path / "qemu.bin")
    assert target["status"].size == 30 and np.all(target["status"] == 0)
    assert np.ptp(target["u_T"], axis=0).max() > 1.0  # the commands move: the reference stepped

"""The built wheel: one top-level package, usm_dyn, that works from a fresh virtual environment."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[2]
#: What the wheel is built from: pyproject's inputs, nothing else of the checkout.
SOURCES = ("pyproject.toml", "README.md", "usm_dyn", "controllers", "codegen", "urdf")


def _run(cmd, **kwargs):
    proc = subprocess.run([str(c) for c in cmd], capture_output=True, text=True, timeout=600, **kwargs)
    assert proc.returncode == 0, f"{cmd} failed ({proc.returncode}):\n{proc.stdout[-3000:]}\n{proc.stderr[-3000:]}"
    return proc


@pytest.fixture(scope="module")
def wheel(tmp_path_factory) -> Path:
    """The wheel, built from a copy of the sources (the checkout stays clean)."""
    tmp = tmp_path_factory.mktemp("wheel")
    src = tmp / "src"
    for name in SOURCES:
        path = ROOT / name
        if path.is_dir():
            shutil.copytree(path, src / name, ignore=shutil.ignore_patterns("__pycache__", "build", "*.pyc"))
        else:
            src.mkdir(exist_ok=True)
            shutil.copy2(path, src / name)
    out = tmp / "dist"
    # No build isolation: setuptools comes from the test extra, so no download.
    _run([sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation", "--quiet", "-w", out, src])
    wheels = list(out.glob("usm_dyn-*.whl"))
    assert len(wheels) == 1, wheels
    return wheels[0]


def wheel_top_level(path: Path) -> set[str]:
    """The top-level names a wheel installs into site-packages."""
    with zipfile.ZipFile(path) as zf:
        tops = {name.split("/")[0] for name in zf.namelist()}
    return {t.removesuffix(".py") for t in tops if not t.endswith((".dist-info", ".data"))}


def test_the_wheel_holds_only_usm_dyn_with_its_data(wheel):
    assert wheel_top_level(wheel) == {"usm_dyn"}
    with zipfile.ZipFile(wheel) as zf:
        names = set(zf.namelist())
        top_level = [n for n in names if n.endswith(".dist-info/top_level.txt")]
        if top_level:  # setuptools writes it; it must agree
            assert zf.read(top_level[0]).decode().split() == ["usm_dyn"]
    for member in (
        "usm_dyn/py.typed",
        "usm_dyn/data/usm_params.toml",
        "usm_dyn/data/usm_thesis.urdf",
        "usm_dyn/data/usm_gripper.urdf",
        "usm_dyn/controllers/motion/aidc.py",
        "usm_dyn/codegen/build.py",
        "usm_dyn/codegen/compiler/fastcall.c",
        "usm_dyn/experiments/sweep/task.py",
    ):
        assert member in names, f"{member} missing from the wheel"


@pytest.fixture(scope="module")
def venv(wheel, tmp_path_factory) -> Path:
    """A fresh virtual environment with the wheel installed. Its dependencies
    (Pinocchio, casadi, ...) are borrowed from the test environment through a
    ``.pth`` line, so nothing is downloaded; usm_dyn itself comes only from the wheel
    (the test environment's editable install is a finder that a borrowed path does not run)."""
    env = tmp_path_factory.mktemp("venv") / "venv"
    _run([sys.executable, "-m", "venv", "--without-pip", env])
    py = env / "bin" / "python"
    _run([sys.executable, "-m", "pip", "--python", py, "install", "--no-deps", "--quiet", wheel])
    purelib = Path(_run([py, "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"]).stdout.strip())
    # The test environment's resolved paths (cmeel's Pinocchio lives in a path
    # that a .pth file of its own adds), without its editable finder of usm_dyn.
    borrowed = [p for p in sys.path if p and Path(p).resolve().is_relative_to(Path(sys.prefix).resolve())]
    (purelib / "zz_test_dependencies.pth").write_text("\n".join(borrowed) + "\n")
    return env


def _in_venv(venv: Path, *args, cwd: Path, check: bool = True):
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "USM_DYN_DATA")}
    cmd = [str(a) for a in args]
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=600, cwd=cwd, env=env)
    if check:
        assert proc.returncode == 0, f"{cmd} failed:\n{proc.stdout[-2000:]}\n{proc.stderr[-2000:]}"
    return proc


def test_the_installed_package_comes_from_the_wheel_and_controllers_is_not_top_level(venv, tmp_path):
    py = venv / "bin" / "python"
    where = _in_venv(
        venv,
        py,
        "-c",
        "import usm_dyn, usm_dyn.controllers.motion.aidc as a, usm_dyn.codegen.build as b;"
        "print(usm_dyn.__file__); print(a.__file__); print(usm_dyn.plant.parameters.data_dir())",
        cwd=tmp_path,
    )
    for line in where.stdout.split():
        assert Path(line).resolve().is_relative_to(venv.resolve()), f"{line} is not from the wheel's venv"
    for name in ("controllers", "codegen"):
        proc = _in_venv(venv, py, "-c", f"import {name}", cwd=tmp_path, check=False)
        assert proc.returncode != 0 and "ModuleNotFoundError" in proc.stderr, proc.stderr


def test_usm_runs_from_the_wheel(venv, tmp_path):
    usm = venv / "bin" / "usm"
    help_text = _in_venv(venv, usm, "--help", cwd=tmp_path).stdout
    for command in ("simulate", "view", "report", "codegen"):
        assert command in help_text
    _in_venv(venv, usm, "simulate", "passive", "--t-final", "0.2", "--quiet", "--save", "run.npz", cwd=tmp_path)
    with np.load(tmp_path / "run.npz") as run:
        assert run["t"][-1] == pytest.approx(0.2)
        assert run["x"].shape[1] == 29 and np.all(np.isfinite(run["x"]))


def test_the_installed_codegen_hashes_its_own_sources(venv, tmp_path):
    """The cache key of the installed package equals the checkout's: the
    generator finds its sources by module, wherever it is installed."""
    from usm_dyn.api import load
    from usm_dyn.codegen.build import cache_key

    out = _in_venv(
        venv,
        venv / "bin" / "python",
        "-c",
        "import usm_dyn; from usm_dyn.codegen.build import cache_key; print(cache_key(usm_dyn.load('thesis')))",
        cwd=tmp_path,
    )
    assert out.stdout.strip() == cache_key(load("thesis"))

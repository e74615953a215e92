"""Bad and edge inputs, as a careless user gives them: each is refused with a
UsmError (one ``error:`` line from the CLI) that says what was expected, before
any long work, and nothing is left half-written."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from conftest import random_state

import usm_dyn
import usm_dyn.cli as cli
from usm_dyn.errors import ParameterError, ResultFileError, StateError, UsmError
from usm_dyn.experiments.registry import get_scenario
from usm_dyn.storage import STALE_AFTER_S, write_text_atomic

ROOT = Path(__file__).resolve().parents[1]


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


# ----------------------------------------------------------------- the CLI
@pytest.mark.parametrize(
    "argv, expected",
    [
        (["simulate", "passive", "--t-final", "1e300"], "--t-final: expected a value <= 1e+06 s"),
        (["simulate", "passive", "--dt-out", "1e-12"], "output samples; at most"),
        (["simulate", "passive", "--dt-out", "0"], "--dt-out: expected a value > 0 s"),
        (["simulate", "passive", "--rtol", "0"], "--rtol: expected a value >= 1e-13"),
        (["simulate", "passive", "--max-step", "1e-300"], "steps at least; at most"),
        (
            ["simulate", "thesis-motion", "--controller", "sta", "--fixed-step", "1e-300", "--method", "RK23"],
            "fixed_step = ",
        ),
        (["simulate", "thesis-motion", "--theta", "-1,0.1,0.8,0.1"], "--theta: expected a value >= 0, got -1"),
        (["simulate", "thesis-valve", "--sensor-noise", "1e300"], "--sensor-noise: expected a value <= 10000 N, N m"),
        (["simulate", "passive", "--save", ""], "expected a path, got an empty string"),
        (["simulate", "thesis-motion", "--model-error", "1.5"], "--model-error: expected a value < 1, got 1.5"),
        (
            ["simulate", "thesis-motion", "--model-error", "0.1", "--seed", "-2"],
            "--seed: expected a value >= 0, got -2",
        ),
        (["simulate", "thesis-motion", "--stuck"], "--stuck: for thesis-valve only, not 'thesis-motion'"),
        (["simulate", "passive", "--model-error", "0.1"], "--model-error: for thesis-motion, thesis-valve only"),
        (["simulate", "passive", "--bogus"], "unrecognized arguments: --bogus"),
        (["urdf", "--check", "--out", "/nonexistent/folder"], "no such folder to check"),
        (["codegen", "--out", "/proc/version"], "exists and is not a folder"),
        (["codegen", "--out", "/proc/usm-dyn-test"], "cannot write in /proc"),
    ],
    ids=lambda v: v if isinstance(v, str) else " ".join(v)[:40],
)
def test_cli_refuses_bad_options_in_one_line(capsys, argv, expected):
    start = time.perf_counter()
    one_error_line(capsys, argv, expected)
    assert time.perf_counter() - start < 20.0  # refused up front, not after a run


@pytest.mark.parametrize("flag", ["--save", "--html", "--plot"])
def test_output_targets_are_checked_before_the_run(capsys, tmp_path, flag):
    """A folder where a file belongs (and a file where a folder belongs) is
    refused at once, naming the user's path: a 100 s closed loop never starts."""
    target = tmp_path / "existing"
    (target.mkdir() if flag != "--plot" else target.write_text("a file"))
    start = time.perf_counter()
    err = one_error_line(capsys, ["simulate", "thesis-motion", flag, str(target)], str(target))
    assert time.perf_counter() - start < 10.0 and ".tmp" not in err


def test_view_outputs_are_checked_before_the_export(capsys, tmp_path, passive_npz):
    (tmp_path / "folder").mkdir()
    one_error_line(capsys, ["view", str(passive_npz), "--html", str(tmp_path / "folder")], "is a folder")
    one_error_line(capsys, ["view", str(passive_npz), "--screenshot", str(tmp_path / "folder")], "is a folder")


@pytest.fixture(scope="module")
def passive_npz(tmp_path_factory) -> Path:
    usm = usm_dyn.load("thesis")
    run = usm_dyn.simulate(usm, get_scenario("passive").initial_state(usm), 0.2, dt_out=0.05)
    return run.save(tmp_path_factory.mktemp("runs") / "passive.npz")


@pytest.fixture(scope="module")
def valve_npz(tmp_path_factory) -> Path:
    from usm_dyn.experiments.thesis_valve import thesis_valve

    run = thesis_valve("ic", t_final=0.1, dt_out=0.05)
    return run.save(tmp_path_factory.mktemp("runs") / "valve.npz")


def _edited(source: Path, dest: Path, meta=None, **arrays) -> Path:
    data = dict(np.load(source))
    m = json.loads(str(data["meta"]))
    if meta is not None:
        meta(m)
    data.update(arrays)
    data["meta"] = np.array(json.dumps(m))
    np.savez(dest, **data)
    return dest


@pytest.mark.parametrize(
    "case, expected",
    [
        ("n_joints", "model.n_joints must be a whole number"),
        ("wall", "contact metadata is malformed"),
        ("no samples", "has no samples"),
        ("t strings", "t must be a 1-D array of times"),
        ("t 2-D", "t must be a 1-D array of times"),
        ("t nan", "finite, increasing times"),
        ("eta strings", "signal 'eta_ee_d' must hold numbers"),
        ("text file", "is not a .npz archive"),
    ],
)
def test_view_of_a_malformed_run_is_one_line(capsys, tmp_path, valve_npz, case, expected):
    data = dict(np.load(valve_npz))
    out = tmp_path / "bad.npz"
    if case == "n_joints":
        _edited(valve_npz, out, meta=lambda m: m["model"].update(n_joints=float("inf")))
    elif case == "wall":
        _edited(valve_npz, out, meta=lambda m: m["contact"][1].update(point=[0.0, 0.0]))
    elif case == "no samples":
        _edited(valve_npz, out, **{k: v[:0] for k, v in data.items() if k != "meta"})
    elif case == "t strings":
        _edited(valve_npz, out, t=data["t"].astype(str))
    elif case == "t 2-D":
        _edited(valve_npz, out, t=data["t"][None, :])
    elif case == "t nan":
        _edited(valve_npz, out, t=np.where(np.arange(data["t"].size) == 1, np.nan, data["t"]))
    elif case == "eta strings":
        _edited(valve_npz, out, eta_ee_d=data["eta_ee_d"].astype(str))
    else:
        out.write_text("a text file with the wrong suffix")
    one_error_line(capsys, ["view", str(out), "--html", str(tmp_path / "r.html")], expected)
    assert not (tmp_path / "r.html").exists()


def test_view_with_a_controller_given_as_a_string_still_exports(tmp_path, valve_npz, capsys):
    out = _edited(valve_npz, tmp_path / "odd.npz", meta=lambda m: m.update(controller="aidc"))
    assert cli.main(["view", str(out), "--html", str(tmp_path / "r.html")]) == 0
    assert (tmp_path / "r.html").stat().st_size > 1000


@pytest.mark.parametrize(
    "argv, expected",
    [
        (["--max-fps", "1e-300", "--html", "r.html"], "max_fps: expected 0.01 to 1000"),
        (["--screenshot", "s.png", "--at", "nan"], "--at: expected a time in the run"),
        (["--screenshot", "s.png", "--at", "-5"], "--at: expected a time in the run"),
        (["--screenshot", "s.png", "--at", "1e9"], "--at: expected a time in the run"),
    ],
)
def test_view_options_out_of_range(capsys, tmp_path, passive_npz, argv, expected, monkeypatch):
    monkeypatch.chdir(tmp_path)
    one_error_line(capsys, ["view", str(passive_npz), *argv], expected)


# ----------------------------------------------------------------- the API
def test_api_entry_points_refuse_wrong_types():
    with pytest.raises(UsmError, match="unknown variant"):
        usm_dyn.load(["thesis"])
    with pytest.raises(ParameterError, match="chain: expected a ChainSpec"):
        usm_dyn.from_chain(None)
    with pytest.raises(ResultFileError, match="expected a file path"):
        usm_dyn.load_result(None)
    with pytest.raises(ParameterError, match="usm: expected a UsmModel"):
        usm_dyn.simulate("thesis", np.zeros(29), 1.0)


def test_malformed_matrices_gains_and_observers(thesis, rng):
    x = random_state(thesis, rng)
    for bad in ("heavy", np.eye(3), np.full((6, 6), np.nan), [[1j] * 6] * 6):
        with pytest.raises(StateError, match="ee_inertia"):
            thesis.forward_dynamics(x, ee_inertia=bad)
    for gamma in (float("nan"), -1.0, "1", None):
        with pytest.raises(ParameterError, match="gamma"):
            thesis.state_derivative(x, gamma=gamma)
    x0 = get_scenario("passive").initial_state(thesis)
    for observers in ([1], 5, [print]):
        with pytest.raises(ParameterError, match="observers"):
            usm_dyn.simulate(thesis, x0, 0.1, observers=observers)


def test_unserialisable_metadata_is_refused_before_writing(tmp_path, thesis):
    run = usm_dyn.simulate(thesis, get_scenario("passive").initial_state(thesis), 0.05, dt_out=0.05)
    odd = usm_dyn.SimulationResult(run.t, run.x, run.layout, {"thing": object()})
    with pytest.raises(ParameterError, match="JSON-serialisable"):
        odd.save(tmp_path / "run.npz")
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("backend", ["numpy", "compiled"])
def test_inputs_are_checked_at_every_time_not_only_at_zero(backend):
    """Right at t = 0, a scalar (or the wrong length) later: on the compiled
    backend it would otherwise be broadcast to every thruster."""
    usm = usm_dyn.load("thesis", backend=backend)
    m, n = usm.n_thrusters, usm.n_joints
    x0 = get_scenario("passive").initial_state(usm)
    for late in (1.0, np.ones(m - 1), "1"):

        def inputs(t, x, late=late):
            return (np.zeros(m) if t == 0 else late), np.zeros(n)

        with pytest.raises(StateError, match="u_T"):
            usm_dyn.simulate(usm, x0, 0.1, inputs=inputs)


@pytest.mark.parametrize("backend", ["numpy", "compiled"])
def test_states_beyond_the_bounds_are_refused_alike_on_both_backends(backend, rng):
    """A velocity of 1e160 or a position of 1e300 passed the old checks and
    gave NaN from numpy and finite numbers from C. Now both refuse them, and
    every public method returns finite values at the bounds."""
    usm = usm_dyn.load("thesis", backend=backend)
    L = usm.layout
    methods = (
        "mass_matrix",
        "coriolis",
        "coriolis_matrix",
        "damping",
        "restoring",
        "thrust_matrix",
        "drag_regressor",
        "kinetic_energy",
        "potential_energy",
        "forward_dynamics",
        "state_derivative",
    )
    for part, value in (("zeta", 1e160), ("eta1", 1e300), ("q", 1e7)):
        x = random_state(usm, rng)
        x[getattr(L, part).start] = value
        for name in methods:
            with pytest.raises(StateError, match=f"{part}\\[0\\] = .* beyond"):
                getattr(usm, name)(x)
        with pytest.raises(StateError, match="beyond"):
            usm.inverse_dynamics(x, np.zeros(usm.nv), np.zeros(usm.nv))
    x = random_state(usm, rng)
    x[L.zeta] = 0.99e4 * np.sign(rng.normal(size=usm.nv))
    x[L.eta1] = 0.99e6
    for name in methods:
        assert np.all(np.isfinite(getattr(usm, name)(x))), name


def test_complex_string_and_matrix_values_are_refused(thesis):
    x = get_scenario("passive").initial_state(thesis)
    with pytest.raises(StateError, match="complex"):
        thesis.mass_matrix(x + 0j)
    with pytest.raises(StateError, match="strings"):
        thesis.mass_matrix([str(v) for v in x])
    with pytest.raises(ParameterError, match="flat list"):
        usm_dyn.load("thesis", theta=[[0.2, 0.1], [0.8, 0.1]])
    with pytest.raises(ParameterError, match="flat list"):
        usm_dyn.load("thesis", current=[[0.1], [0.0], [0.0]])
    with pytest.raises(ParameterError, match="real numbers"):
        usm_dyn.load("thesis", theta=["0.2", "0.1", "0.8", "0.1"])


def test_a_tiny_horizon_keeps_its_first_sample(thesis):
    run = usm_dyn.simulate(thesis, get_scenario("passive").initial_state(thesis), 1e-300)
    assert run.t.tolist() == [0.0, 1e-300]


# ---------------------------------------------------------------- writes
def test_saving_over_a_symlink_or_a_device_is_refused(tmp_path):
    real = tmp_path / "real.txt"
    real.write_text("keep me")
    link = tmp_path / "link.txt"
    link.symlink_to(real)
    with pytest.raises(UsmError, match="symbolic link"):
        write_text_atomic(link, "new")
    assert link.is_symlink() and real.read_text() == "keep me"
    with pytest.raises(UsmError, match="not a regular file"):
        write_text_atomic("/dev/null", "new")
    assert Path("/dev/null").is_char_device()


def test_a_stale_temporary_file_of_a_killed_writer_is_removed_on_the_next_write(tmp_path):
    target = tmp_path / "run.txt"
    stale = tmp_path / ".run.txt.abc123.tmp"
    fresh = tmp_path / ".run.txt.def456.tmp"  # perhaps a writer at work right now
    other = tmp_path / ".other.txt.abc123.tmp"
    for path in (stale, fresh, other):
        path.write_text("partial")
    old = time.time() - 2 * STALE_AFTER_S
    os.utime(stale, (old, old))
    os.utime(other, (old, old))
    write_text_atomic(target, "done")
    assert target.read_text() == "done"
    assert not stale.exists() and fresh.exists() and other.exists()


_SLOW_SAVE = """
import sys, time
import numpy as np
import usm_dyn.cli as cli
write = np.savez_compressed
def slow(fh, **arrays):
    write(fh, **arrays)
    print("writing", flush=True)
    time.sleep(60)
np.savez_compressed = slow
sys.exit(cli.main(["simulate", "passive", "--t-final", "0.1", "--quiet", "--save", sys.argv[1]]))
"""


def test_sigterm_during_a_save_leaves_no_temporary_file(tmp_path):
    target = tmp_path / "run.npz"
    proc = subprocess.Popen(
        [sys.executable, "-c", _SLOW_SAVE, str(target)],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        cwd=tmp_path,
    )
    try:
        for line in proc.stdout:
            if "writing" in line:
                break
        assert list(tmp_path.glob(".run.npz.*.tmp"))  # the save is under way
        proc.send_signal(signal.SIGTERM)
        assert proc.wait(timeout=30) == 130
    finally:
        proc.kill()
        proc.wait()
    assert "interrupted" in proc.stderr.read()
    assert list(tmp_path.iterdir()) == []


# ----------------------------------------------------------------- codegen cache
@pytest.mark.parametrize("damage", ["empty manifest", "not JSON", "a list", "altered sizes", "truncated library"])
def test_a_corrupt_codegen_cache_entry_is_rebuilt(tmp_path, damage, rng):
    """Detected by the checksums recorded at build time and rebuilt, never
    loaded (a truncated library would kill the process with SIGBUS)."""
    from usm_dyn.codegen.build import cache_key, ensure_built

    chain = ("LSL", "yz")
    usm = usm_dyn.from_chain(chain)
    built = ensure_built(usm, tmp_path)
    entry = tmp_path / cache_key(usm)
    manifest = entry / "manifest.json"
    if damage == "empty manifest":
        manifest.write_text("")
    elif damage == "not JSON":
        manifest.write_text("{not json")
    elif damage == "a list":
        manifest.write_text("[]")
    elif damage == "altered sizes":
        text = json.loads(manifest.read_text())
        text["functions"][0]["work"]["sz_w"] = 1
        manifest.write_text(json.dumps(text))
    else:
        lib = entry / "libusm.so"
        lib.write_bytes(lib.read_bytes()[: lib.stat().st_size // 3])
    # A fresh process loads the entry (this one has the old library mapped).
    code = (
        f"import sys, numpy as np, usm_dyn; m = usm_dyn.from_chain({chain!r}, backend='compiled', "
        f"cache_dir={str(tmp_path)!r}); x = m.layout.pack([0,0,0],[1,0,0,0],[0,0],np.zeros(8)); "
        "print(float(m.kinetic_energy(x)), m.mass_matrix(x)[0, 0])"
    )
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr[-2000:]
    mass = float(proc.stdout.split()[1])
    x = usm.layout.pack([0, 0, 0], [1, 0, 0, 0], [0, 0], np.zeros(8))
    assert mass == pytest.approx(usm.mass_matrix(x)[0, 0], rel=1e-12)
    assert json.loads(manifest.read_text())["cache_key"] == cache_key(usm) and built.path.exists()

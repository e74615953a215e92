"""Bad and edge inputs, as a careless user gives them: each is refused with a
UsmError (one ``error:`` line from the CLI) that says what was expected, before
any long work, and nothing is left half-written."""

from __future__ import annotations

import json
import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from conftest import one_error_line, random_state

import usm_dyn
import usm_dyn.cli as cli
from usm_dyn.errors import ParameterError, ResultFileError, StateError, UsmError
from usm_dyn.experiments.registry import get_scenario
from usm_dyn.plant.parameters import data_dir
from usm_dyn.storage import STALE_AFTER_S, write_text_atomic

ROOT = Path(__file__).resolve().parents[2]


# ----------------------------------------------------------------- the CLI
@pytest.mark.parametrize(
    "argv, expected",
    [
        (["simulate", "passive", "--t-final", "1e300"], "--t-final: expected a value <= 1e+06 s"),
        (["simulate", "passive", "--dt-out", "1e-12"], "output samples; at most"),
        (
            ["simulate", "thesis-motion", "--control-rate", "100000", "--t-final", "1e5"],
            "controller samples; at most 1e+07",
        ),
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


@pytest.mark.parametrize(
    "argv, expected",
    [
        (
            ["sweep", "thesis-motion", "--samples", "1000000000000", "--vary", "theta=scale:uniform:0.5:2"],
            "1000000000000 samples (1 grid points x 1000000000000 draws); at most 1000000",
        ),
        (
            ["sweep", "thesis-motion", "--vary", "model_error=linspace:0:0.5:65536"]
            + ["--vary", "theta=scale:linspace:0.5:2:65536"],
            "4294967296 samples (4294967296 grid points x 1 draws)",  # exact integers, no int64 wrap
        ),
        (["simulate", "thesis-motion", "--control-rate", "100000", "--t-final", "1e6"], "controller samples; at most"),
        (
            ["sweep", "thesis-motion", "--t-final", "1e5", "--vary", "control_rate=grid:10,100000"],
            "controller samples; at most",  # each grid value checked, not only the fixed options
        ),
    ],
    ids=["draws", "grid", "control samples", "control samples in a sweep"],
)
def test_each_resource_bound_is_refused_within_a_second(capsys, tmp_path, argv, expected):
    """Refused from the arithmetic, before anything is drawn or allocated (the
    second call is timed: the first imports the modules)."""
    argv = [*argv, "--out", str(tmp_path / "s"), "--serial"] if argv[0] == "sweep" else argv
    one_error_line(capsys, argv, expected)
    start = time.perf_counter()
    one_error_line(capsys, argv, expected)
    assert time.perf_counter() - start < 1.0
    assert not (tmp_path / "s").exists()


def test_a_rollout_beyond_the_memory_is_refused_within_a_second(thesis, x0):
    start = time.perf_counter()
    with pytest.raises(usm_dyn.UsmError, match=r"1 robots x 1000000000 steps need .* GiB .* to spare"):
        usm_dyn.rollout(thesis, x0, np.zeros(thesis.n_thrusters + thesis.n_joints), 1e-3, steps=10**9)
    assert time.perf_counter() - start < 1.0


def test_a_diverging_loop_says_when_and_which_state_and_leaves_no_empty_folder(capsys, tmp_path):
    """A derivative gain far beyond what a 20 Hz loop with a sample of delay holds
    (each sample multiplies the error): the loop leaves the state's bounds within
    a second. The message names the time and the state, not the API's bound alone,
    and the --plot folder checked before the run is not left behind empty."""
    plot = tmp_path / "figures" / "deep"
    argv = ["simulate", "thesis-motion", "--controller", "id", "--control-rate", "20", "--delay-samples", "1"]
    argv += ["--gain", "K_D=50000", "--method", "RK23", "--fixed-step", "0.005", "--t-final", "3", "--quiet"]
    err = one_error_line(capsys, [*argv, "--plot", str(plot)], "the closed loop diverged at t = ")
    t = float(re.search(r"diverged at t = ([0-9.e+-]+) s", err).group(1))
    assert 0.05 < t < 1.0  # a few samples after the start, not at the horizon
    assert re.search(r"zeta\[\d+\] = [-0-9.e+]+ there", err) and "beyond the largest accepted magnitude" in err
    assert not (tmp_path / "figures").exists()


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
        # communicate, not wait: it drains both pipes, so a chatty child cannot block on a full one
        _, err = proc.communicate(timeout=90)
        assert proc.returncode == 130
    finally:
        proc.kill()
        proc.wait()
    assert "interrupted" in err
    assert list(tmp_path.iterdir()) == []


# ----------------------------------------------------------------- codegen cache
@pytest.fixture(scope="module")
def one_link_entry(tmp_path_factory):
    """A cache holding the model library of one L link (the quickest to build)."""
    from usm_dyn.codegen.build import ensure_built

    root = tmp_path_factory.mktemp("one-link-cache")
    ensure_built(usm_dyn.from_chain(("L", "")), root)
    return root


@pytest.mark.parametrize("damage", ["empty manifest", "not JSON", "a list", "altered sizes", "truncated library"])
def test_a_corrupt_codegen_cache_entry_is_rebuilt(tmp_path, damage, one_link_entry):
    """Detected by the checksums recorded at build time and rebuilt, never
    loaded (a truncated library would kill the process with SIGBUS)."""
    import shutil

    from usm_dyn.codegen.build import cache_key, ensure_built

    chain = ("L", "")
    usm = usm_dyn.from_chain(chain)
    shutil.copytree(one_link_entry, tmp_path, dirs_exist_ok=True)
    built = ensure_built(usm, tmp_path)
    assert not built.built  # found in the cache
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
        f"cache_dir={str(tmp_path)!r}); x = m.layout.pack([0,0,0],[1,0,0,0],[],np.zeros(6)); "
        "print(float(m.kinetic_energy(x)), m.mass_matrix(x)[0, 0])"
    )
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr[-2000:]
    mass = float(proc.stdout.split()[1])
    x = usm.layout.pack([0, 0, 0], [1, 0, 0, 0], [], np.zeros(6))
    assert mass == pytest.approx(usm.mass_matrix(x)[0, 0], rel=1e-12)
    assert json.loads(manifest.read_text())["cache_key"] == cache_key(usm) and built.path.exists()


# ----------------------------------------------------------------- the model and its files
@pytest.fixture(scope="module")
def x0(thesis):
    return get_scenario("passive").initial_state(thesis)


def test_every_error_is_a_usm_error():
    for cls in (
        usm_dyn.StateError,
        usm_dyn.ParameterError,
        usm_dyn.VariantError,
        usm_dyn.ModelError,
        usm_dyn.NonFiniteError,
        usm_dyn.ResultFileError,
    ):
        assert issubclass(cls, usm_dyn.UsmError)


def test_wrong_state_length(thesis, x0):
    with pytest.raises(usm_dyn.StateError, match=r"a state of 29 numbers .*, got shape \(28,\)"):
        thesis.mass_matrix(x0[:-1])
    with pytest.raises(usm_dyn.StateError, match=r"a batch of them \(N, 29\) with N >= 1, got shape \(2, 28\)"):
        thesis.forward_dynamics(np.zeros((2, 28)))  # a batch of two too-short states
    with pytest.raises(usm_dyn.StateError, match=r"29 numbers .*, got shape \(2, 3, 29\)"):
        thesis.forward_dynamics(np.zeros((2, 3, 29)))  # a batch has one leading axis


def test_non_finite_state(thesis, x0):
    x = x0.copy()
    x[-3] = np.nan
    with pytest.raises(usm_dyn.StateError, match=r"finite values, got \[nan\] at indices \[26\]"):
        thesis.damping(x)
    x[-3] = np.inf
    with pytest.raises(usm_dyn.StateError, match="finite"):
        usm_dyn.simulate(thesis, x, 1.0)


def test_quaternion_far_from_unit(thesis, x0):
    x = x0.copy()
    x[3:7] *= 1.01
    with pytest.raises(usm_dyn.StateError, match=r"unit norm.*\|p\| = 1.01"):
        thesis.coriolis(x)


def test_unknown_variant():
    with pytest.raises(usm_dyn.VariantError, match=r"unknown variant 'snake'; expected one of \['gripper', 'thesis'\]"):
        usm_dyn.load("snake")


def test_urdf_without_the_links_the_parameters_name(tmp_path):
    text = (data_dir() / "usm_thesis.urdf").read_text().replace('"link_3"', '"link_three"')
    bad = tmp_path / "renamed.urdf"
    bad.write_text(text)
    with pytest.raises(usm_dyn.ModelError, match=r"lacks links \['link_3'\]"):
        usm_dyn.load("thesis", urdf=bad)


def test_urdf_whose_link_disagrees_with_its_kind(tmp_path):
    text = (
        (data_dir() / "usm_thesis.urdf").read_text().replace('<mass value="31.41592653589793"/>', '<mass value="30"/>')
    )
    bad = tmp_path / "heavy.urdf"
    bad.write_text(text)
    with pytest.raises(usm_dyn.ModelError, match="link_4 should be a kind-M link"):
        usm_dyn.load("thesis", urdf=bad)


def test_urdf_of_another_variant(tmp_path):
    with pytest.raises(usm_dyn.ModelError, match="9 joints, chain 'LSLSMSLSL' needs 8"):
        usm_dyn.load("thesis", urdf=data_dir() / "usm_gripper.urdf")


def test_missing_or_broken_urdf(tmp_path):
    with pytest.raises(usm_dyn.ModelError, match="cannot read URDF"):
        usm_dyn.load("thesis", urdf=tmp_path / "none.urdf")
    broken = tmp_path / "broken.urdf"
    broken.write_text("<robot name='x'><link name='a'>")
    with pytest.raises(usm_dyn.ModelError, match="cannot load URDF|cannot parse URDF"):
        usm_dyn.load("thesis", urdf=broken)


def test_bad_theta_and_current():
    with pytest.raises(usm_dyn.ParameterError, match=r"theta \[C_d1, C_d4, C_dC, C_dL\]: expected 4 numbers, got 3"):
        usm_dyn.load("thesis", theta=[0.1, 0.2, 0.3])
    with pytest.raises(usm_dyn.ParameterError, match=r"C_dC: expected a number >= 0, got -0.5"):
        usm_dyn.load("thesis", theta=[0.1, 0.2, -0.5, 0.1])
    with pytest.raises(usm_dyn.ParameterError, match="current: expected finite numbers"):
        usm_dyn.load("thesis", current=[0, np.nan, 0])


def test_bad_chain():
    with pytest.raises(usm_dyn.ParameterError, match="3 links need 2 joint axes, got 1"):
        usm_dyn.from_chain(("LSL", "y"))
    with pytest.raises(usm_dyn.ParameterError, match=r"unknown link kinds \['Q'\]"):
        usm_dyn.from_chain(("LQ", "y"))
    with pytest.raises(usm_dyn.ParameterError, match="joint axes must be x, y or z"):
        usm_dyn.from_chain(("LL", "w"))


def test_bad_link_index_is_not_an_index_error(thesis, x0):
    for i in (9, -1, 1.5, True):
        with pytest.raises(usm_dyn.StateError, match=r"link index: expected an integer in 0..8"):
            thesis.link_jacobian(x0, i)


def test_bad_inputs(thesis, x0):
    with pytest.raises(usm_dyn.StateError, match="u_T: expected 10 thruster inputs"):
        thesis.forward_dynamics(x0, np.zeros(9), np.zeros(8))
    with pytest.raises(usm_dyn.StateError, match="u_J: expected 8 joint torques"):
        thesis.state_derivative(x0, np.zeros(10), np.zeros(7))
    with pytest.raises(usm_dyn.StateError, match="h_ee: expected an end-effector wrench of 6 numbers"):
        thesis.forward_dynamics(x0, h_ee=[1, 2, 3])
    with pytest.raises(usm_dyn.StateError, match="inputs"):
        usm_dyn.simulate(thesis, x0, 1.0, inputs=lambda t, x: np.zeros(10))
    with pytest.raises(usm_dyn.StateError, match="u_T"):
        usm_dyn.simulate(thesis, x0, 1.0, inputs=lambda t, x: (np.zeros(3), np.zeros(8)))


def test_bad_solver_options(thesis, x0):
    with pytest.raises(usm_dyn.ParameterError, match="method: expected one of"):
        usm_dyn.simulate(thesis, x0, 1.0, method="Euler")
    with pytest.raises(usm_dyn.ParameterError, match=r"t_final \[s\]: expected a number > 0"):
        usm_dyn.simulate(thesis, x0, -1.0)
    with pytest.raises(usm_dyn.ParameterError, match="rtol"):
        usm_dyn.simulate(thesis, x0, 1.0, rtol=0)


def test_missing_or_corrupt_result_file(tmp_path):
    with pytest.raises(usm_dyn.ResultFileError, match="no result file"):
        usm_dyn.load_result(tmp_path / "none.npz")
    corrupt = tmp_path / "corrupt.npz"
    corrupt.write_bytes(b"PK\x03\x04 not really a zip")
    with pytest.raises(usm_dyn.ResultFileError, match="not a .npz archive|not a readable .npz"):
        usm_dyn.load_result(corrupt)
    foreign = tmp_path / "foreign.npz"
    np.savez(foreign, a=np.zeros(3))
    with pytest.raises(usm_dyn.ResultFileError, match=r"lacks \['t', 'x', 'meta'\]"):
        usm_dyn.load_result(foreign)


@pytest.fixture
def good_toml():
    from usm_dyn.plant.parameters import data_dir

    return (data_dir() / "usm_params.toml").read_text()


@pytest.mark.parametrize(
    "edit, where",
    [
        (lambda t: None, "not found"),
        (lambda t: "rho = [1,", "cannot read parameter file"),
        (lambda t: t.replace("[environment]", "[environs]"), "lacks the tables ['[environment]']"),
        (lambda t: t.replace("rho = 1000.0", "rho = -1000.0"), "[environment] rho: expected a number > 0"),
        (lambda t: t.replace("rho = 1000.0", 'rho = "water"'), "[environment] rho: expected a finite number"),
        (lambda t: t.replace("rho = 1000.0", "rho = 1000.0\nrhoo = 3.0"), "[environment] has unknown fields ['rhoo']"),
        (lambda t: t.replace("C_dL = 0.1 ", "# C_dL = 0.1 "), "[hydrodynamics] lacks the fields ['C_dL']"),
        (
            lambda t: t.replace("direction = [0.0, 1.0, 0.0]", "direction = [0.0, 2.0, 0.0]", 1),
            "[link_kinds.L.thrusters[0]] thruster direction: expected a unit vector",
        ),
        (lambda t: t.replace("length = 0.75", "length = 0.0", 1), "[link_kinds.L] link kind 'L' length"),
        (lambda t: t.replace('links = "LSLSMSLSL"', 'links = "LSLQMSLSL"', 1), "unknown link kinds ['Q']"),
    ],
    ids=[
        "missing",
        "malformed",
        "no-table",
        "negative",
        "string",
        "unknown-field",
        "incomplete",
        "thruster",
        "zero-length",
        "unknown-kind",
    ],
)
def test_bad_parameter_files_name_the_file_and_the_field(tmp_path, good_toml, edit, where):
    from usm_dyn.errors import ParameterError, ParameterFileError
    from usm_dyn.plant.parameters import load_parameters

    path = tmp_path / "params.toml"
    text = edit(good_toml)
    if text is not None:
        path.write_text(text)
    with pytest.raises(ParameterFileError) as info:
        load_parameters(path)
    assert isinstance(info.value, ParameterError) and str(path) in str(info.value) and where in str(info.value)


def test_a_custom_parameter_file_is_used(tmp_path, good_toml, rng):
    """A denser sea, written to a copy: the drag, proportional to rho (spec §3),
    follows the file, and so does the parameter digest."""
    from conftest import random_state

    from usm_dyn.plant.parameters import load_parameters

    path = tmp_path / "params.toml"
    path.write_text(good_toml.replace("rho = 1000.0", "rho = 1025.0"))
    params = load_parameters(path)
    assert params.environment.rho == 1025.0 and params.source == str(path)
    assert params.digest() != load_parameters().digest()
    sea, lake = usm_dyn.load("thesis", params=params), usm_dyn.load("thesis")
    x = random_state(lake, rng)
    np.testing.assert_allclose(sea.damping(x), 1.025 * lake.damping(x), rtol=1e-12)


# ----------------------------------------------------------------- one validation for both backends
def _state_inputs(x0: np.ndarray) -> dict:
    """18 ways to pass a state, good and bad."""
    nan, inf = x0.copy(), x0.copy()
    nan[-1], inf[0] = np.nan, np.inf
    return {
        "array": x0,
        "list": list(x0),
        "tuple": tuple(x0),
        "column": x0[:, None],
        "batch of one": x0[None, :],
        "batch of two": np.stack([x0, 0.5 * x0 + 0.5 * np.r_[np.zeros(3), x0[3:7], np.zeros(x0.size - 7)]]),
        "empty batch": np.zeros((0, x0.size)),
        "float32": x0.astype(np.float32),
        "complex, zero imaginary": x0.astype(complex),
        "complex": x0 + 1e-3j,
        "bool": np.ones(x0.size, dtype=bool),
        "object": x0.astype(object),
        "matrix": np.asmatrix(x0),
        "nan": nan,
        "inf": inf,
        "short": x0[:-1],
        "3-D": np.zeros((2, 3, x0.size)),
        "none": None,
    }


def _outcome(usm, method: str, x):
    args = (np.zeros(usm.nv), np.zeros(usm.nv)) if method == "inverse_dynamics" else ()
    try:
        value = getattr(usm, method)(x, *args)
    except usm_dyn.UsmError as exc:
        return ("refused", type(exc).__name__, str(exc))
    return ("ok", [np.asarray(v, dtype=float) for v in (value if isinstance(value, tuple) else (value,))])


@pytest.fixture(scope="module")
def backends_pair():
    chain = ("LSMSL", "yzyz")  # the derivatives tests' robot: its libraries are built once for the suite
    return usm_dyn.from_chain(chain), usm_dyn.from_chain(chain, backend="compiled")


@pytest.mark.filterwarnings("ignore:the matrix subclass:PendingDeprecationWarning")
def test_the_validation_grid_gives_identical_outcomes_on_both_backends(backends_pair, rng):
    """Every public batched method x 18 state inputs (14 x 18 = 252 cases): the
    same refusal with the same message, or the same values, on numpy and compiled."""
    from conftest import random_state

    from usm_dyn.plant.model import BATCHED_METHODS

    numpy_usm, compiled_usm = backends_pair
    x0 = random_state(numpy_usm, rng)
    cases = [(m, name, x) for m in BATCHED_METHODS for name, x in _state_inputs(x0).items()]
    assert len(cases) == 252
    refused = 0
    for method, name, x in cases:
        a, b = _outcome(numpy_usm, method, x), _outcome(compiled_usm, method, x)
        assert a[0] == b[0], (method, name, a, b)
        if a[0] == "refused":
            refused += 1
            assert a[1:] == b[1:], (method, name)
            assert "\n" not in a[2] and len(a[2]) <= 500, (method, name, a[2])  # its array part at most 300
        else:
            for u, v in zip(a[1], b[1]):
                np.testing.assert_allclose(v, u, rtol=1e-8, atol=1e-8, err_msg=f"{method}, {name}")
    # the good ones: an array, a list, a tuple, a batch of one or two, float32 (complex is refused, imaginary or not)
    assert refused == 252 - 6 * len(BATCHED_METHODS)

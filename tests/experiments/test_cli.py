"""The command line's success paths, each checked by what it wrote."""

from __future__ import annotations

import json

import numpy as np
import pytest

import usm_dyn.cli as cli
from usm_dyn.simulation.result import load_result


def run(argv, capsys) -> str:
    assert cli.main(argv) == 0, capsys.readouterr().err
    return capsys.readouterr().out


def test_simulate_passive_in_a_current(tmp_path, capsys):
    """A constant current enters the run: the model's metadata holds it, and the
    drag it adds changes the motion against the same run in still water."""
    still, moving = tmp_path / "still.npz", tmp_path / "current.npz"
    run(["simulate", "passive", "--t-final", "0.5", "--quiet", "--save", str(still)], capsys)
    run(["simulate", "passive", "--t-final", "0.5", "--quiet", "--current", "0,0,0.3", "--save", str(moving)], capsys)
    a, b = load_result(still), load_result(moving)
    assert b.meta["model"]["current"] == [0.0, 0.0, 0.3] and a.meta["model"]["current"] == [0.0, 0.0, 0.0]
    # the upward current pulls the body up relative to still water
    assert b.positions[-1, 2] - a.positions[-1, 2] > 1e-4


def test_simulate_thesis_motion_with_solver_options(tmp_path, capsys):
    out = tmp_path / "rk45.npz"
    printed = run(
        [
            "simulate",
            "thesis-motion",
            "--controller",
            "id",
            "--t-final",
            "0.2",
            "--quiet",
            "--method",
            "RK45",
            "--rtol",
            "1e-5",
            "--atol",
            "1e-7",
            "--max-step",
            "0.01",
            "--dt-out",
            "0.02",
            "--save",
            str(out),
        ],
        capsys,
    )
    result = load_result(out)
    solver = result.meta["solver"]
    assert (solver["method"], solver["rtol"], solver["atol"], solver["max_step"]) == ("RK45", 1e-5, 1e-7, 0.01)
    assert np.allclose(result.t, np.arange(0, 0.2 + 1e-12, 0.02))
    assert solver["nfev"] >= 6 * 0.2 / 0.01  # RK45 makes at least 6 evaluations per step of at most 0.01 s
    assert "simulated thesis-motion with id" in printed


def test_simulate_thesis_motion_at_a_fixed_step(tmp_path, capsys):
    out = tmp_path / "fixed.npz"
    run(
        [
            "simulate",
            "thesis-motion",
            "--controller",
            "sta",
            "--t-final",
            "0.1",
            "--quiet",
            "--method",
            "RK23",
            "--fixed-step",
            "0.005",
            "--save",
            str(out),
        ],
        capsys,
    )
    solver = load_result(out).meta["solver"]
    assert solver["fixed_step"] == 0.005 and solver["method"] == "RK23"
    steps = round(0.1 / 0.005)
    assert 3 * steps <= solver["nfev"] <= 3 * steps + 4 * 2  # three stages a step (and a start per segment)


def test_simulate_thesis_motion_on_the_compiled_backend(tmp_path, capsys):
    out = tmp_path / "compiled.npz"
    run(
        ["simulate", "thesis-motion", "--t-final", "0.3", "--quiet", "--backend", "compiled", "--save", str(out)],
        capsys,
    )
    result = load_result(out)
    assert result.meta["model"]["backend"] == "compiled" and result.meta["compiled_loop"] is True
    assert result.meta["controller"]["name"] == "aidc" and np.all(np.isfinite(result.signals["u_T"]))


def test_urdf_writes_the_files_and_check_tells_stale_from_current(tmp_path, capsys):
    from usm_dyn.plant.parameters import data_dir

    printed = run(["urdf", "--out", str(tmp_path)], capsys)
    for name in ("usm_thesis.urdf", "usm_gripper.urdf"):
        assert (tmp_path / name).read_text() == (data_dir() / name).read_text()
        assert f"wrote {tmp_path / name}" in printed
    assert "up to date" in run(["urdf", "--check", "--out", str(tmp_path)], capsys)
    (tmp_path / "usm_thesis.urdf").write_text("<robot/>")
    assert cli.main(["urdf", "--check", "--out", str(tmp_path)]) == 2
    assert "out of date" in capsys.readouterr().err and "usm_thesis.urdf" in (tmp_path / "usm_thesis.urdf").name


@pytest.mark.xdist_group("chromium")  # Chromium is counted machine-wide by the browser tests
def test_view_screenshot_writes_a_picture_of_the_robot(tmp_path, capsys, chromium):
    from PIL import Image

    npz = tmp_path / "run.npz"
    run(["simulate", "passive", "--t-final", "0.3", "--quiet", "--save", str(npz)], capsys)
    png = tmp_path / "shot.png"
    assert f"saved {png}" in run(["view", str(npz), "--screenshot", str(png), "--at", "0.2"], capsys)
    image = np.asarray(Image.open(png).convert("RGB"), dtype=int)
    red, blue = image[..., 0], image[..., 2]
    assert image.shape[2] == 3 and ((red > 150) & (red - blue > 100)).mean() > 0.001  # the orange robot


def test_report_on_a_short_horizon_writes_runs_figures_and_the_table(tmp_path, capsys):
    printed = run(["report", "thesis-motion", "--out", str(tmp_path), "--t-final", "2", "--controllers", "id"], capsys)
    table = (tmp_path / "comparison.md").read_text().splitlines()
    assert table[0].startswith("| run |") and table[2].startswith("| id |")
    cells = [c.strip() for c in table[2].strip("|").split("|")]
    assert float(cells[1]) < 1e-3  # RMS position error of exact-model ID over the last second
    back = load_result(tmp_path / "batch" / "runs" / "id.npz")
    assert back.t[-1] == pytest.approx(2.0) and back.meta["controller"]["name"] == "id"
    assert (tmp_path / "id_eta_ee.png").stat().st_size > 0 and "saved" in printed
    csv_rows = (tmp_path / "comparison.csv").read_text().splitlines()
    assert csv_rows[1].split(",")[0] == "id"
    assert json.loads(str(np.load(tmp_path / "batch" / "runs" / "id.npz")["meta"]))["scenario"] == "thesis-motion"
    assert "| id | ok |" in (tmp_path / "batch" / "summary.md").read_text()


def test_simulate_with_model_error_records_it_and_wrongs_the_controller(tmp_path, capsys):
    """--model-error with --seed on both scenarios: the metadata names it, and
    the same seed gives the same run while another seed gives another."""
    runs = {}
    for tag, argv in (
        ("a", ["thesis-motion", "--controller", "id", "--seed", "3"]),
        ("b", ["thesis-motion", "--controller", "id", "--seed", "3"]),
        ("c", ["thesis-motion", "--controller", "id", "--seed", "4"]),
        ("valve", ["thesis-valve", "--controller", "ic", "--seed", "3"]),
    ):
        path = tmp_path / f"{tag}.npz"
        run(["simulate", *argv, "--model-error", "0.3", "--t-final", "0.1", "--quiet", "--save", str(path)], capsys)
        runs[tag] = load_result(path)
    assert runs["a"].meta["model_error"] == {"error": 0.3, "seed": 3, "payload_mass_kg": 2.0}
    assert runs["valve"].meta["model_error"]["seed"] == 3
    np.testing.assert_array_equal(runs["a"].signals["tau_c"], runs["b"].signals["tau_c"])
    assert np.abs(runs["a"].signals["tau_c"] - runs["c"].signals["tau_c"]).max() > 0.1


def test_ctrl_c_stops_a_long_numpy_run_within_seconds(tmp_path):
    """A Ctrl-C (SIGINT) in the middle of a long run on the Python loop ends the command
    promptly with status 130 and one line, and writes no partial result."""
    import signal
    import subprocess
    import sys
    import time

    out = tmp_path / "run.npz"
    cmd = [sys.executable, "-m", "usm_dyn", "simulate", "thesis-motion", "--controller", "sta", "--quiet"]
    # SIGINT at its default in the child: a suite started in the background (`make test &`) ignores it,
    # and an ignored SIGINT is inherited, so the command would never see the Ctrl-C it is tested with.
    proc = subprocess.Popen(
        [*cmd, "--save", str(out)],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),
    )
    time.sleep(8.0)  # past the imports and the start, inside the integration (100 s of STA: minutes)
    assert proc.poll() is None, proc.communicate()
    sent = time.monotonic()
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=60)
    waited = time.monotonic() - sent
    assert proc.returncode == 130
    assert "interrupted" in err.lower() and "Traceback" not in err
    assert waited < 5.0, f"{waited:.1f} s from SIGINT to exit"
    assert not out.exists()

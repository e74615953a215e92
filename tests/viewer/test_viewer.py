"""The scene the viewer draws, the meshcat replay and its HTML export, and the
``usm view`` command line. The browser test is in ``test_browser.py``.

The scene's poses are checked against what they must show, computed another
way: the URDF's visual origins read by yourdfpy, the model's thrust matrix,
Pinocchio's frame placement, scipy's Euler angles.
"""

from __future__ import annotations

import base64
import re

import numpy as np
import pytest
import umsgpack
import yourdfpy
from conftest import random_state
from scipy.spatial.transform import Rotation

import usm_dyn
import usm_dyn.cli as cli
from usm_dyn.errors import ParameterError, ResultFileError, UsmError
from usm_dyn.experiments.registry import get_scenario
from usm_dyn.simulation.result import SimulationResult
from usm_dyn.viewer.scene import (
    EE,
    EE_REFERENCE,
    THRUSTERS,
    VALVE,
    SceneModel,
    SceneStyle,
    ValveGeometry,
    frame_indices,
    run_frames,
)

#: Chromium is counted machine-wide (no process may be left): one test worker runs them all.
pytestmark = pytest.mark.xdist_group("chromium")


@pytest.fixture
def x0(thesis):
    return get_scenario("thesis-motion").initial_state(thesis)


@pytest.fixture
def x0_gripper(gripper):
    return get_scenario("thesis-valve").initial_state(gripper)


@pytest.fixture(scope="module")
def passive_run():
    """A short passive run, with a made-up thrust signal for the arrows to draw."""
    usm = usm_dyn.load("thesis")
    run = usm_dyn.simulate(usm, get_scenario("passive").initial_state(usm), 1.0, dt_out=0.02)
    u_T = 10.0 * np.sin(np.outer(run.t, np.arange(1, usm.n_thrusters + 1)))
    return SimulationResult(run.t, run.x, run.layout, {**run.meta, "scenario": "passive"}, {"u_T": u_T})


def test_link_cylinders_sit_where_the_urdf_puts_them(thesis, rng):
    urdf = yourdfpy.URDF.load(thesis.urdf_source, load_meshes=False, build_scene_graph=False)
    x = random_state(thesis, rng)
    poses = SceneModel(thesis).poses(x)
    for i in range(thesis.n_links):
        p, R = thesis.link_pose(x, i)
        visual = urdf.link_map[f"link_{i}"].visuals[0]
        T_link = np.eye(4)
        T_link[:3, :3], T_link[:3, 3] = R, p
        np.testing.assert_allclose(poses[f"usm/visuals/link_{i}_0"].T, T_link @ visual.origin, atol=1e-12)


def test_thrust_arrows_add_up_to_the_thrust_on_the_base(thesis, rng):
    """Each arrow is |u| / scale long along sign(u) beta_t; their force vectors
    sum to the base-force rows of B(x) u (thesis 2.33), rotated to inertial."""
    scene = SceneModel(thesis)
    x = random_state(thesis, rng)
    u = rng.normal(0.0, 20.0, thesis.n_thrusters)
    scale = 25.0
    poses = scene.poses(x, u, newtons_per_metre=scale)
    total = np.zeros(3)
    # u_T order: the links tail to head, each link's thrusters in parameter-file order (spec §2).
    thrusters = [(i, th) for i, kind in enumerate(thesis.kinds) for th in kind.thrusters]
    for k in range(thesis.n_thrusters):
        arrow = poses[f"{THRUSTERS}/{k}"].T
        length = poses[f"{THRUSTERS}/{k}/shaft"].scale[1]
        assert length == pytest.approx(abs(u[k]) / scale)
        assert poses[f"{THRUSTERS}/{k}/head"].T[1, 3] == pytest.approx(length)
        total += scale * length * arrow[:3, 1]
        # The arrow starts on the link's surface: one radius from the thruster's point.
        link, thruster = thrusters[k]
        p, R = thesis.link_pose(x, link)
        assert np.linalg.norm(arrow[:3, 3] - (p + R @ np.array(thruster.point))) == pytest.approx(
            thesis.kinds[link].radius
        )
    w, *v = x[thesis.layout.p]
    R_base = Rotation.from_quat([*v, w]).as_matrix()
    np.testing.assert_allclose(total, R_base @ (thesis.thrust_matrix(x) @ u)[:3], atol=1e-9)


def test_zero_thrust_draws_no_arrow(thesis, x0):
    poses = SceneModel(thesis).poses(x0, np.zeros(thesis.n_thrusters))
    for k in range(thesis.n_thrusters):
        assert max(poses[f"{THRUSTERS}/{k}/shaft"].scale) < 1e-4
        assert max(poses[f"{THRUSTERS}/{k}/head"].scale) < 1e-4


def test_end_effector_and_reference_frames(thesis, rng):
    x = random_state(thesis, rng)
    eta_d = np.array([2.0, -0.5, 3.0, 0.3, -0.2, 1.1])
    poses = SceneModel(thesis).poses(x, eta_ee_d=eta_d)
    np.testing.assert_allclose(poses[EE].T, thesis.ee_placement(x).homogeneous, atol=1e-12)
    np.testing.assert_allclose(poses[EE_REFERENCE].T[:3, 3], eta_d[:3])
    np.testing.assert_allclose(
        poses[EE_REFERENCE].T[:3, :3], Rotation.from_euler("XYZ", eta_d[3:]).as_matrix(), atol=1e-12
    )
    assert EE_REFERENCE not in SceneModel(thesis).poses(x)


def test_valve_wheel_turns_by_the_valve_angle_about_its_axis(gripper, x0_gripper):
    axis = np.array([1.0, 0.0, 0.0])
    scene = SceneModel(gripper, valve=ValveGeometry(np.zeros(3), axis))
    R0 = scene.poses(x0_gripper, valve_angle=0.0)[VALVE].T[:3, :3]
    R1 = scene.poses(x0_gripper, valve_angle=0.7)[VALVE].T[:3, :3]
    turn = Rotation.from_matrix(R1 @ R0.T).as_rotvec()
    np.testing.assert_allclose(turn, 0.7 * axis, atol=1e-12)
    np.testing.assert_allclose(R0[:, 1], axis, atol=1e-12)  # the wheel's cylinder axis is the valve's


def test_frames_are_thinned_to_the_frame_rate_and_keep_both_ends():
    t = np.linspace(0.0, 10.0, 1001)  # 100 samples per second
    idx = frame_indices(t, 25.0)
    np.testing.assert_array_equal(idx[:3], [0, 4, 8])
    assert idx[-1] == 1000 and np.all(np.diff(idx) > 0)
    t = np.linspace(0.0, 10.0, 1002)  # the last sample is off the stride
    assert frame_indices(t, 25.0)[-1] == 1001
    np.testing.assert_array_equal(frame_indices(np.linspace(0, 1, 11), 25.0), np.arange(11))


def test_run_frames_trail_and_arrow_scale(passive_run):
    usm = usm_dyn.load("thesis")
    frames = run_frames(passive_run, SceneModel(usm, SceneStyle(max_fps=25.0, arrow_length=0.5, trail_pieces=7)))
    kept = frame_indices(passive_run.t, 25.0)  # 50 samples per second: every second one
    np.testing.assert_allclose(frames.times, passive_run.t[kept])
    assert frames.newtons_per_metre == pytest.approx(np.max(np.abs(passive_run.signals["u_T"])) / 0.5)
    lengths = np.array([p.scale[1] for p in frames.poses[f"{THRUSTERS}/0/shaft"]])
    assert lengths.max() <= 0.5 + 1e-12
    # The pieces cover the path without gaps, and appear in time order once reached.
    joined = np.concatenate([frames.trail_points[0]] + [p[1:] for p in frames.trail_points[1:]])
    np.testing.assert_allclose(joined, frames.ee_path)
    assert len(frames.trail_points) == 7 and np.all(np.diff(frames.trail_times) > 0)
    assert frames.trail_times[-1] == pytest.approx(passive_run.t[-1])
    ee = np.array([usm.ee_placement(x).translation for x in passive_run.x])
    np.testing.assert_allclose(frames.ee_path, ee[kept], atol=1e-12)


def test_bad_style_and_bad_signals_are_usm_errors(passive_run):
    with pytest.raises(ParameterError, match="max_fps"):
        SceneStyle(max_fps=0)
    with pytest.raises(ParameterError, match="trail_pieces"):
        SceneStyle(trail_pieces=0)
    bad = SimulationResult(
        passive_run.t, passive_run.x, passive_run.layout, passive_run.meta, {"u_T": passive_run.signals["u_T"][:, :3]}
    )
    with pytest.raises(ResultFileError, match="u_T"):
        run_frames(bad, SceneModel(usm_dyn.load("thesis")))


def _commands(page: str) -> list[dict]:
    """The meshcat commands embedded in a static page."""
    blobs = re.findall(r"data:application/octet-binary;base64,([A-Za-z0-9+/=]+)", page)
    return [umsgpack.unpackb(base64.b64decode(b)) for b in blobs]


def test_html_export_holds_the_scene_and_the_whole_animation(passive_run, tmp_path):
    from usm_dyn.viewer.meshcat_viewer import export_html

    path = export_html(passive_run, tmp_path / "replay.html", SceneStyle(max_fps=25.0))
    page = path.read_text()
    commands = _commands(page)
    objects = {c["path"] for c in commands if c["type"] == "set_object"}
    usm = usm_dyn.load("thesis")
    for i in range(usm.n_links):
        assert f"/meshcat/usm/visuals/link_{i}_0" in objects
    for k in range(usm.n_thrusters):
        assert f"/meshcat/usm/thrusters/{k}/shaft/body" in objects
    (animation,) = [c for c in commands if c["type"] == "set_animation"]
    clips = {a["path"]: a["clip"] for a in animation["animations"]}
    n_frames = frame_indices(passive_run.t, 25.0).size
    ee = clips["/meshcat/usm/ee"]
    (position,) = [tr for tr in ee["tracks"] if tr["name"] == ".position"]
    assert len(position["keys"]) == n_frames
    last = usm.ee_placement(passive_run.x[-1]).translation
    np.testing.assert_allclose(position["keys"][-1]["value"], last, atol=1e-12)
    assert position["keys"][-1]["time"] / ee["fps"] == pytest.approx(passive_run.t[-1])
    # Offline: no address but XML namespaces, and a caption naming the run.
    urls = set(re.findall(r"https?://[^\s\"'<>)]+", page))
    assert all("w3.org" in u for u in urls), urls
    assert "usm-dyn: passive" in page and "#t=" not in page.split("<script>")[0]


def test_replay_serves_the_run_and_stops_its_server(passive_run, viewers):
    import urllib.request

    from usm_dyn.viewer.meshcat_viewer import replay

    server = viewers(replay(passive_run, open_browser=False))
    assert server.running() and server.url.startswith("http://127.0.0.1:")
    with urllib.request.urlopen(server.url, timeout=10) as response:
        page = response.read().decode()
    assert any(c["type"] == "set_animation" for c in _commands(page))
    server.close()
    assert not server.running()


@pytest.mark.parametrize(
    "content, message",
    [
        (None, "no result file"),
        (b"not a zip file", "is not a .npz archive (not a zip file)"),
    ],
)
def test_usm_view_of_a_missing_or_corrupt_file_is_one_line(tmp_path, capsys, content, message):
    path = tmp_path / "run.npz"
    if content is not None:
        path.write_bytes(content)
    assert cli.main(["view", str(path)]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: ") and message in err and len(err.strip().splitlines()) == 1


def test_usm_view_of_a_file_that_is_not_a_run(tmp_path, capsys):
    path = tmp_path / "other.npz"
    np.savez(path, a=np.zeros(3))
    assert cli.main(["view", str(path)]) == 2
    assert "not a usm-dyn result" in capsys.readouterr().err
    with pytest.raises(UsmError):
        usm_dyn.load_result(path)


def test_usm_view_writes_the_html_and_serves_without_it(passive_run, tmp_path, capsys, monkeypatch):
    run = passive_run.save(tmp_path / "run.npz")
    assert cli.main(["view", str(run), "--html", str(tmp_path / "r.html")]) == 0
    assert (tmp_path / "r.html").stat().st_size > 100_000
    assert f"saved {tmp_path / 'r.html'}" in capsys.readouterr().out
    served = []
    monkeypatch.setattr(
        cli.commands, "serve", lambda viewer, what: (served.append((viewer.running(), what)), viewer.close())
    )
    assert cli.main(["view", str(run), "--no-browser"]) == 0
    assert served == [(True, f"replay of {run}")]
    assert cli.main(["view", str(run), "--at", "1"]) == 2
    assert "--at applies with --screenshot" in capsys.readouterr().err


def test_simulate_view_streams_the_run_then_serves_its_replay(tmp_path, capsys, monkeypatch):
    from usm_dyn.viewer import meshcat_viewer as viewer_module

    seen, served = [], []
    original = viewer_module.LiveView.update
    monkeypatch.setattr(
        viewer_module.LiveView,
        "update",
        lambda self, t, x, signals: (seen.append((t, np.asarray(signals["u_T"]).shape)), original(self, t, x, signals)),
    )
    monkeypatch.setattr(viewer_module.LiveView, "due", lambda self, t: True)  # every step, not 10 per second
    monkeypatch.setattr(cli.commands, "serve", lambda viewer, what: (served.append(what), viewer.close()))
    html = tmp_path / "live.html"
    assert (
        cli.main(["simulate", "passive", "--t-final", "0.3", "--view", "--no-browser", "--quiet", "--html", str(html)])
        == 0
    )
    out = capsys.readouterr().out
    assert "live view at http://127.0.0.1:" in out and f"saved {html}" in out
    times = [t for t, _ in seen]
    assert len(times) > 3 and np.all(np.diff(times) > 0) and times[-1] == pytest.approx(0.3)
    assert {shape for _, shape in seen} == {(usm_dyn.load("thesis").n_thrusters,)}
    assert served == ["the run's replay"]
    assert cli.main(["simulate", "passive", "--t-final", "0.1", "--no-browser"]) == 2
    assert "--no-browser applies with --view" in capsys.readouterr().err


def test_live_arrows_are_scaled_to_the_largest_thrust_so_far(thesis, x0, viewers):
    from usm_dyn.viewer.meshcat_viewer import LiveView

    live = viewers(LiveView(thesis, SceneStyle(arrow_length=0.5, live_min_thrust=1.0), open_browser=False))
    u = np.zeros(thesis.n_thrusters)
    lengths = []
    for peak in (0.5, 5.0, 2.0):  # below the floor, a new peak, then smaller
        u[0] = peak
        lengths.append(live.poses(x0, {"u_T": u})[f"{THRUSTERS}/0/shaft"].scale[1])
    np.testing.assert_allclose(lengths, [0.5 * 0.5 / 1.0, 0.5, 0.5 * 2.0 / 5.0])

"""The robot in a browser, with meshcat: a replay of a saved run, a live view
of a run as it integrates, and a self-contained HTML replay.

- :func:`replay` serves a saved run's replay page (``usm view run.npz``).
  meshcat's own "Animations" panel plays, pauses, scrubs and sets the speed
  (``timeScale``).
- :class:`LiveView` is a :class:`~usm_dyn.simulation.observers.RunObserver` that draws the
  run's accepted steps while it integrates (``usm simulate ... --view``).
- :func:`export_html` writes that page to a file, which replays the run with
  no server and no network (``--html out.html``): meshcat's static export,
  which embeds its viewer script, plus a caption and ``#t=<seconds>`` in the
  address to open it paused at a time.

Where the nodes are comes from :mod:`usm_dyn.viewer.scene`; what they look like is
here. The robot's link cylinders are Pinocchio's
:class:`~pinocchio.visualize.MeshcatVisualizer` loading of the URDF visuals.
Everything runs from the installed ``meshcat`` package (its viewer script is
in the package); nothing is fetched from the internet. This module imports
meshcat, so :mod:`usm_dyn` does not import it.
"""

from __future__ import annotations

import contextlib
import html as html_lib
import http.server
import io
import threading
import time
import warnings
import webbrowser
from pathlib import Path
from typing import Mapping

import numpy as np
import pinocchio as pin

from usm_dyn.errors import ViewerError
from usm_dyn.plant.model import UsmModel
from usm_dyn.simulation.observers import RunObserver
from usm_dyn.storage import write_text_atomic
from usm_dyn.viewer.scene import (
    EE,
    EE_REFERENCE,
    REFERENCE_PATH,
    ROBOT,
    THRUSTERS,
    TRAIL,
    VALVE,
    WALL,
    NodePose,
    RunFrames,
    SceneModel,
    SceneStyle,
    ValveGeometry,
    WallGeometry,
    homogeneous,
    model_of,
    rotation_taking_y_to,
    run_frames,
    surroundings_of,
    world_nodes,
)

try:
    with warnings.catch_warnings():  # meshcat 0.3 imports pyzmq's deprecated ioloop module
        warnings.simplefilter("ignore", DeprecationWarning)
        import meshcat
    import meshcat.geometry as mg
    from meshcat.animation import Animation, AnimationClip, AnimationTrack
    from pinocchio.visualize import MeshcatVisualizer
except ImportError as exc:  # pragma: no cover - meshcat is a dependency
    raise ViewerError(f"the viewer needs the meshcat package: {exc}") from exc

_THRUST_COLOUR = 0xE8C21A
_REFERENCE_ALPHA = 0.45
_AXIS_COLOURS = (0xD62728, 0x2CA02C, 0x1F77B4)  # x, y, z


def _material(colour: int, opacity: float = 1.0) -> "mg.MeshLambertMaterial":
    return mg.MeshLambertMaterial(color=colour, opacity=opacity, transparent=opacity < 1.0)


def _translation(p) -> np.ndarray:
    return homogeneous(np.eye(3), p)


def _axis_pose(axis: int, length: float) -> np.ndarray:
    """Pose of a cylinder (meshcat's lie along y) that draws ``axis`` from the origin."""
    direction = np.eye(3)[axis]
    return homogeneous(rotation_taking_y_to(direction), 0.5 * length * direction)


class MeshcatViewer:
    """A meshcat server and the scene of one robot in it.

    Args:
        scene: The robot and its surroundings.
        open_browser: Open the viewer's address in the default browser.

    Raises:
        ViewerError: the meshcat server does not start.
    """

    def __init__(self, scene: SceneModel, open_browser: bool = False):
        self.scene = scene
        try:
            # meshcat prints its address on stdout; we report it ourselves.
            with contextlib.redirect_stdout(io.StringIO()):
                self.vis = meshcat.Visualizer()
        except Exception as exc:  # zmq, tornado and subprocess errors differ by platform
            raise ViewerError(f"cannot start the meshcat server: {exc}") from exc
        self.url = self.vis.url()
        try:
            self._draw_scene()
        except BaseException:
            self.close()
            raise
        if open_browser:
            webbrowser.open(self.url, new=2)

    # ------------------------------------------------------------- building
    def _draw_scene(self) -> None:
        scene, vis, style = self.scene, self.vis, self.scene.style
        # The server sends a connecting browser its scene tree in the order the
        # nodes were made: the background, grid and camera first, so that the
        # page looks right while the robot and a long animation arrive.
        vis["/Background"].set_property("top_color", [0.93, 0.94, 0.95])
        vis["/Background"].set_property("bottom_color", [0.55, 0.58, 0.62])
        vis["/Grid"].set_property("visible", False)
        vis["/Axes"].set_property("visible", False)
        self.aim_at(np.zeros((1, 3)))
        robot = MeshcatVisualizer(scene.usm.pin_model, None, scene.visual_model)
        robot.initViewer(viewer=vis)
        robot.loadViewerModel(rootNodeName=ROBOT)
        for k in range(scene.n_thrusters):
            node = vis[f"{THRUSTERS}/{k}"]
            node["shaft/body"].set_object(mg.Cylinder(1.0, style.arrow_radius), _material(_THRUST_COLOUR))
            node["shaft/body"].set_transform(_translation([0.0, 0.5, 0.0]))
            node["head/body"].set_object(
                mg.Cylinder(style.arrow_head, radiusTop=0.0, radiusBottom=2.5 * style.arrow_radius),
                _material(_THRUST_COLOUR),
            )
            node["head/body"].set_transform(_translation([0.0, 0.5 * style.arrow_head, 0.0]))
        self._draw_axes(EE, 1.0)
        if scene.valve is not None:
            self._draw_valve(scene.valve)
        if scene.wall is not None:
            self._draw_wall(scene.wall)

    def _draw_axes(self, path: str, opacity: float) -> None:
        size, radius = self.scene.style.frame_size, 0.4 * self.scene.style.arrow_radius
        for axis, colour in enumerate(_AXIS_COLOURS):
            node = self.vis[f"{path}/{'xyz'[axis]}"]
            node.set_object(mg.Cylinder(size, radius), _material(colour, opacity))
            node.set_transform(_axis_pose(axis, size))

    def _draw_valve(self, valve: ValveGeometry) -> None:
        wheel = self.vis[VALVE]
        wheel["disc"].set_object(mg.Cylinder(0.04, 0.25), _material(0xB03030, 0.8))
        wheel["spoke"].set_object(mg.Box([0.5, 0.05, 0.06]), _material(0x602020))  # shows the turning
        wheel.set_transform(homogeneous(rotation_taking_y_to(valve.axis), valve.centre))

    def _draw_wall(self, wall: WallGeometry) -> None:
        node = self.vis[WALL]
        thickness = 0.05
        node["slab"].set_object(mg.Box([3.0, thickness, 3.0]), _material(0x7A8A99, 0.35))
        # Just behind the valve wheel, so that the wheel stays in view.
        node["slab"].set_transform(_translation([0.0, 0.5 * thickness + 0.03, 0.0]))
        node.set_transform(homogeneous(rotation_taking_y_to(wall.normal), wall.point))

    def aim_at(self, points: np.ndarray) -> None:
        """Point the camera at the middle of ``points`` (k, 3) [m], from far
        enough to see them all, looking from behind the robot's left side.

        meshcat 0.3's orbit controls always look at the render origin, so the
        scene (meshcat's ``/meshcat`` root) is shifted to put the middle there
        (its floor grid and origin axes, which would then mislead, are hidden).
        """
        points = np.asarray(points, dtype=float).reshape(-1, 3)
        centre = 0.5 * (points.min(axis=0) + points.max(axis=0))
        extent = max(float(np.max(points.max(axis=0) - points.min(axis=0))), 1.0)
        offset = 0.95 * extent * np.array([-0.55, -0.8, 0.45])
        self.vis.set_transform(_translation(-centre))
        # The camera node is y-up (three.js) inside meshcat's z-up scene.
        self.vis["/Cameras/default/rotated/<object>"].set_property("position", [offset[0], offset[2], -offset[1]])

    def aim_at_state(self, x) -> None:
        """Point the camera at the robot in state ``x`` (spec §1)."""
        poses = self.scene.poses(x)
        self.aim_at(np.array([poses[name].T[:3, 3] for name in world_nodes(poses)]))

    # -------------------------------------------------------------- drawing
    def show(self, poses: Mapping[str, NodePose]) -> None:
        """Move the nodes to ``poses`` now (a live view)."""
        for name, pose in poses.items():
            self.vis[name].set_transform(pose.matrix())

    def show_path(self, path: str, points: np.ndarray, colour: int) -> None:
        """Draw (or redraw) a polyline through ``points`` (k, 3) [m]."""
        points = np.asarray(points, dtype=np.float32).reshape(-1, 3)
        if len(points) >= 2:
            self.vis[path].set_object(mg.Line(mg.PointsGeometry(points.T), mg.LineBasicMaterial(color=colour)))

    def load_replay(self, frames: RunFrames, play: bool = True) -> None:
        """Put a whole run into the scene as an animation (meshcat's animation
        panel then plays, pauses, scrubs and sets the speed)."""
        if frames.reference_path is not None:
            self._draw_axes(EE_REFERENCE, _REFERENCE_ALPHA)
            self.show_path(REFERENCE_PATH, frames.reference_path, 0x999999)
        for k, points in enumerate(frames.trail_points):
            self.show_path(f"{TRAIL}/{k}", points, 0x111111)
        self.aim_at(np.array([pose.T[:3, 3] for name in world_nodes(frames.poses) for pose in frames.poses[name]]))
        fps = 1.0 / float(np.median(np.diff(frames.times))) if frames.times.size > 1 else 1.0
        keys = list(np.round(frames.times * fps, 9))
        clips = {}
        for name, poses in frames.poses.items():
            T = np.array([p.T for p in poses])
            tracks = {}
            # A track that never leaves the identity (an arrow's shaft, the
            # heads' rotation) would only make the page bigger.
            if np.any(T[:, :3, 3]):
                tracks["position"] = AnimationTrack("position", "vector3", keys, T[:, :3, 3].tolist())
            if np.any(T[:, :3, :3] != np.eye(3)):
                tracks["quaternion"] = AnimationTrack(
                    "quaternion", "quaternion", keys, [_quaternion_xyzw(M) for M in T]
                )
            if poses[0].scale is not None:
                tracks["scale"] = AnimationTrack("scale", "vector3", keys, [list(p.scale) for p in poses])
            clips[self.vis[name].path] = AnimationClip(tracks=tracks, fps=fps)
        for k, t_show in enumerate(frames.trail_times):
            # Hidden until the run reaches the piece's end, then shown to the end.
            track = AnimationTrack("visible", "boolean", [0.0, float(np.round(t_show * fps, 9))], [False, True])
            clips[self.vis[f"{TRAIL}/{k}"].path] = AnimationClip(tracks={"visible": track}, fps=fps)
        self.vis.set_animation(Animation(clips=clips, default_framerate=fps), play=play, repetitions=1)

    def static_html(self, title: str, caption: str) -> str:
        """The scene as one self-contained HTML page (meshcat's static export).

        The page adds a caption and understands ``#t=<seconds>`` in its
        address: it then opens paused at that time of the animation.
        """
        try:
            page = self.vis.static_html()
        except Exception as exc:
            raise ViewerError(f"the meshcat server did not return the scene: {exc}") from exc
        page = page.replace("<title>MeshCat</title>", f"<title>{html_lib.escape(title)}</title>", 1)
        extra = _CAPTION.format(caption=html_lib.escape(caption)) + _SEEK_SCRIPT
        if "</body>" not in page:
            raise ViewerError("meshcat's static export has an unexpected layout (no </body>)")
        return page.replace("</body>", extra + "</body>", 1)

    def close(self) -> None:
        """Stop the meshcat server."""
        vis = getattr(self, "vis", None)  # None when the server never started
        proc = None if vis is None else vis.window.server_proc
        if proc is not None and proc.poll() is None:
            proc.kill()
            proc.wait()

    def __enter__(self) -> "MeshcatViewer":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


_CAPTION = """<div id="usm-caption" style="position:absolute;left:8px;bottom:8px;padding:4px 8px;
font:13px sans-serif;color:#111;background:rgba(255,255,255,0.7);border-radius:3px">{caption}</div>
"""

# Opening the page as replay.html#t=12.5 pauses the animation at 12.5 s. The
# scene's commands are decoded asynchronously, so this waits for the animation.
_SEEK_SCRIPT = """<script>
(function () {
  var m = /[#&]t=([0-9.eE+-]+)/.exec(window.location.hash);
  if (!m) { return; }
  var t = parseFloat(m[1]);
  function seek() {
    var a = viewer.animator;
    if (!a.actions.length) { setTimeout(seek, 50); return; }
    a.pause(); a.seek(t); a.display_progress(t);
    document.body.setAttribute("data-usm-time", String(t));
  }
  seek();
})();
</script>
"""


def _quaternion_xyzw(T: np.ndarray) -> list[float]:
    """The rotation of ``T`` as three.js wants it: ``[x, y, z, w]`` (Pinocchio's coefficient order)."""
    return pin.Quaternion(T[:3, :3]).coeffs().tolist()


def scene_of(result, style: SceneStyle | None = None) -> SceneModel:
    """The scene of a saved run: its robot (from the metadata), valve and wall."""
    usm = model_of(result)
    valve, wall = surroundings_of(result, usm)
    return SceneModel(usm, style, valve, wall)


class PageServer:
    """Serves one HTML page on ``127.0.0.1`` from a background thread.

    A replay is served as its self-contained page rather than through the
    meshcat server: that server sends a browser that connects later the
    animation before the scene it animates, and the replay then misbehaves
    (the view changed when it ended, in Chromium).

    Args:
        page: The HTML.
        port: TCP port (0: any free one).
    """

    def __init__(self, page: str, port: int = 0):
        body = page.encode()

        class Handler(http.server.BaseHTTPRequestHandler):
            def do_GET(self):  # noqa: N802 (the http.server API)
                self.send_response(200)
                self.send_header("Content-Type", "text/html; charset=utf-8")
                self.send_header("Content-Length", str(len(body)))
                self.end_headers()
                self.wfile.write(body)

            def log_message(self, *args):  # keep the terminal for our own messages
                pass

        try:
            self._httpd = http.server.ThreadingHTTPServer(("127.0.0.1", port), Handler)
        except OSError as exc:
            raise ViewerError(f"cannot serve the replay on 127.0.0.1:{port}: {exc}") from exc
        self.url = f"http://127.0.0.1:{self._httpd.server_address[1]}/"
        self._thread = threading.Thread(target=self._httpd.serve_forever, name="usm-replay", daemon=True)
        self._thread.start()

    def running(self) -> bool:
        return self._thread.is_alive()

    def close(self) -> None:
        if self._thread.is_alive():
            self._httpd.shutdown()
            self._thread.join()
        self._httpd.server_close()


def replay(result, style: SceneStyle | None = None, open_browser: bool = True) -> PageServer:
    """Serve a saved run's replay (the page of :func:`replay_html`), playing;
    the caller keeps the returned server alive and closes it.

    Args:
        result: A run (:func:`usm_dyn.load_result`).
        style: How it is drawn.
        open_browser: Open the address in the default browser.
    """
    server = PageServer(replay_html(result, style))
    if open_browser:
        webbrowser.open(server.url, new=2)
    return server


def _caption(frames: RunFrames) -> str:
    return (
        f"usm-dyn: {frames.title}. Thrust arrows: 1 m = {frames.newtons_per_metre:.3g} N. "
        "Controls: Open Controls, Animations (play, pause, time, timeScale)."
    )


def replay_html(result, style: SceneStyle | None = None) -> str:
    """A saved run as one self-contained HTML page that replays it (meshcat's
    static export: its viewer script, the scene and the animation).

    It needs no server and no network. ``page.html#t=12.5`` opens it paused
    at 12.5 s.

    Args:
        result: A run (:func:`usm_dyn.load_result`).
        style: How it is drawn.
    """
    scene = scene_of(result, style)
    frames = run_frames(result, scene)
    with MeshcatViewer(scene) as viewer:
        viewer.load_replay(frames)
        return viewer.static_html(f"usm-dyn: {frames.title}", _caption(frames))


def export_html(result, path: str | Path, style: SceneStyle | None = None) -> Path:
    """Write :func:`replay_html` of a saved run to ``path`` (atomically); return the path."""
    return write_text_atomic(path, replay_html(result, style))


class LiveView(RunObserver):
    """Draw a run in meshcat while it integrates.

    Args:
        usm: The robot.
        style: How it is drawn (thrust arrows scaled to the largest thrust so far).
        valve, wall: Surroundings to draw (see :func:`usm_dyn.viewer.scene.surroundings`).
        x0: Initial state, to aim the camera.
        fps: Most frames drawn per second of wall time [1/s].
        open_browser: Open the address in the default browser.
    """

    def __init__(
        self,
        usm: UsmModel,
        style: SceneStyle | None = None,
        valve: ValveGeometry | None = None,
        wall: WallGeometry | None = None,
        x0=None,
        fps: float = 10.0,
        open_browser: bool = True,
    ):
        self.scene = SceneModel(usm, style, valve, wall)
        self.viewer = MeshcatViewer(self.scene, open_browser=open_browser)
        self.url = self.viewer.url
        self._period = 1.0 / fps
        self._next = 0.0
        self._trail: list[np.ndarray] = []
        self._peak = self.scene.style.live_min_thrust
        self._trail_drawn = 0.0
        if x0 is not None:
            self.viewer.aim_at_state(x0)

    def due(self, t: float) -> bool:
        return time.perf_counter() >= self._next

    def poses(self, x: np.ndarray, signals: Mapping[str, np.ndarray]) -> dict[str, NodePose]:
        """The scene at one step, with the arrows scaled to the largest thrust so far."""
        style = self.scene.style
        u_T = signals.get("u_T")
        if u_T is not None:
            self._peak = max(self._peak, float(np.max(np.abs(u_T), initial=0.0)))
        return self.scene.poses(
            x,
            u_T,
            signals.get("eta_ee_d"),
            signals.get("valve_angle"),
            newtons_per_metre=style.newtons_per_metre or self._peak / style.arrow_length,
        )

    def update(self, t: float, x: np.ndarray, signals: Mapping[str, np.ndarray]) -> None:
        self._next = time.perf_counter() + self._period
        poses = self.poses(x, signals)
        if EE_REFERENCE in poses and not self._trail:
            self.viewer._draw_axes(EE_REFERENCE, _REFERENCE_ALPHA)
        self.viewer.show(poses)
        self._trail.append(poses[EE].T[:3, 3].copy())
        if time.perf_counter() >= self._trail_drawn:  # a redrawn line costs more than a pose
            self.viewer.show_path(f"{TRAIL}/live", np.array(self._trail), 0x111111)
            self._trail_drawn = time.perf_counter() + 0.5

    def close(self) -> None:
        self.viewer.close()

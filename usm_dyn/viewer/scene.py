"""What a run looks like: the poses of everything the viewer draws, at one
instant or over a whole run, computed with Pinocchio and free of any viewer.

:mod:`usm_dyn.viewer.meshcat_viewer` draws these nodes with meshcat; this module says where
they are. The nodes (paths in the viewer's scene tree):

- ``usm/visuals/<geometry>``: the link cylinders of the URDF's ``<visual>``
  elements (Pinocchio's visual geometry model, placements ``oMg``);
- ``usm/thrusters/<k>``: one arrow per thruster, in ``u_T`` order. Its
  origin is on the link's surface on the side the thrust pushes, its ``+y``
  axis along ``sign(u_T) beta_t`` (the force on the robot, thesis 2.30), and
  its ``shaft`` child is scaled to ``|u_T| / newtons_per_metre`` along ``y``,
  with the ``head`` at the shaft's end;
- ``usm/ee``: the end-effector frame; ``reference/ee``: the pose the motion
  loop tracks (``eta_ee_d``, thesis (3.1)), when the run has one;
- ``trail/<k>``: the end-effector's path in pieces that appear as the run
  reaches them; ``reference/path``: the whole reference path;
- ``valve/wheel`` (turned by ``valve_angle``) and ``wall``, in valve runs
  (spec §6).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from usm_dyn.errors import ParameterError, ResultFileError, UsmError
from usm_dyn.plant.model import UsmModel
from usm_dyn.plant.parameters import positive_number
from usm_dyn.plant.state import rotation_from_euler_xyz

ROBOT = "usm"
VISUALS = "usm/visuals"
THRUSTERS = "usm/thrusters"
EE = "usm/ee"
EE_REFERENCE = "reference/ee"
REFERENCE_PATH = "reference/path"
TRAIL = "trail"
VALVE = "valve/wheel"
WALL = "wall"

_E_Y = np.array([0.0, 1.0, 0.0])


@dataclass(frozen=True)
class SceneStyle:
    """How a run is drawn.

    Attributes:
        max_fps: Most animation frames per simulated second of a replay [1/s];
            a run sampled more densely is thinned (the viewer interpolates
            between frames).
        arrow_length: Length of the arrow of the largest thrust [m].
        newtons_per_metre: Thrust arrow scale [N/m]; ``None`` (default) fits
            the largest ``|u_T|`` to ``arrow_length``: the run's in a replay,
            the largest so far in a live view.
        live_min_thrust: A live view's arrows are scaled to at least this
            thrust [N], so the first small thrusts are not drawn full length.
        arrow_radius: Radius of a thrust arrow's shaft [m].
        arrow_head: Length of a thrust arrow's head [m]; a shorter arrow is
            shrunk whole, so zero thrust draws nothing.
        frame_size: Length of the axes of the end-effector frames [m].
        trail_pieces: Number of pieces of the end-effector trail of a replay.
    """

    max_fps: float = 10.0
    arrow_length: float = 0.6
    newtons_per_metre: float | None = None
    live_min_thrust: float = 1.0
    arrow_radius: float = 0.015
    arrow_head: float = 0.08
    frame_size: float = 0.3
    trail_pieces: int = 200

    def __post_init__(self) -> None:
        for name in ("max_fps", "arrow_length", "live_min_thrust", "arrow_radius", "arrow_head", "frame_size"):
            object.__setattr__(self, name, positive_number(f"SceneStyle.{name}", getattr(self, name)))
        if not 0.01 <= self.max_fps <= 1000.0:
            raise ParameterError(
                f"SceneStyle.max_fps: expected 0.01 to 1000 frames per simulated second, got {self.max_fps:g}"
            )
        if self.newtons_per_metre is not None:
            object.__setattr__(
                self, "newtons_per_metre", positive_number("SceneStyle.newtons_per_metre", self.newtons_per_metre)
            )
        if not isinstance(self.trail_pieces, int) or isinstance(self.trail_pieces, bool) or self.trail_pieces < 1:
            raise ParameterError(f"SceneStyle.trail_pieces: expected an integer >= 1, got {self.trail_pieces!r}")


@dataclass(frozen=True)
class NodePose:
    """Where one node is: ``T`` (4, 4) in the inertial frame [m], and a scale
    of its own axes (``None``: unscaled)."""

    T: np.ndarray
    scale: tuple[float, float, float] | None = None

    def matrix(self) -> np.ndarray:
        """``T`` with the scale applied (a transform meshcat decomposes)."""
        return self.T if self.scale is None else self.T @ np.diag([*self.scale, 1.0])


@dataclass(frozen=True)
class ValveGeometry:
    """Where the valve is: ``centre`` [m] on its ``axis`` (unit, inertial)."""

    centre: np.ndarray
    axis: np.ndarray


@dataclass(frozen=True)
class WallGeometry:
    """The wall of thesis (2.50): ``point`` [m] on it, ``normal`` (unit) into it."""

    point: np.ndarray
    normal: np.ndarray


def homogeneous(R, p) -> np.ndarray:
    """The (4, 4) transform of rotation ``R`` and translation ``p`` [m]."""
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = p
    return T


def rotation_taking_y_to(direction: np.ndarray) -> np.ndarray:
    """A rotation whose image of ``+y`` is ``direction`` (meshcat's cylinders lie along ``y``)."""
    return pin.Quaternion.FromTwoVectors(_E_Y, np.asarray(direction, dtype=float)).toRotationMatrix()


def world_nodes(poses: dict) -> list[str]:
    """The nodes of ``poses`` placed in the inertial frame (not an arrow's parts)."""
    return [name for name in poses if not name.endswith(("/shaft", "/head"))]


class SceneModel:
    """The robot, its thrusters and its surroundings, posed from states.

    Args:
        usm: The robot.
        style: How it is drawn.
        valve: The valve, if any.
        wall: The wall, if any.
    """

    def __init__(
        self,
        usm: UsmModel,
        style: SceneStyle | None = None,
        valve: ValveGeometry | None = None,
        wall: WallGeometry | None = None,
    ):
        self.usm = usm
        self.style = style or SceneStyle()
        self.valve = valve
        self.wall = wall
        self.visual_model = visual_model(usm)
        self._data = usm.pin_model.createData()
        self._visual_data = self.visual_model.createData()
        kinds = usm.kinds
        self._thrusters = [
            (int(usm.link_joint_ids[i]), np.array(th.point), np.array(th.direction), kinds[i].radius)
            for i, kind in enumerate(kinds)
            for th in kind.thrusters
        ]
        # Visual geometry names are unique in a URDF's Pinocchio model.
        self.visual_names = [f"{VISUALS}/{g.name}" for g in self.visual_model.geometryObjects]

    @property
    def n_thrusters(self) -> int:
        return len(self._thrusters)

    def poses(
        self,
        x: np.ndarray,
        u_T=None,
        eta_ee_d=None,
        valve_angle: float | None = None,
        newtons_per_metre: float | None = None,
    ) -> dict[str, NodePose]:
        """Every moving node's pose at one instant.

        Args:
            x: Plant state (spec §1).
            u_T: Thruster inputs (m,) [N]; ``None``: no thrust drawn.
            eta_ee_d: End-effector reference ``[x, y, z, phi, theta, psi]`` [m,
                rad] (thesis (3.1)); ``None``: no reference frame.
            valve_angle: Valve angle [rad] (valve runs).
            newtons_per_metre: Arrow scale [N/m]; default ``live_min_thrust /
                arrow_length``.

        Returns:
            Node path -> :class:`NodePose`.
        """
        usm, model, data = self.usm, self.usm.pin_model, self._data
        q_pin, _ = usm.layout.to_pinocchio(usm.layout.check(x, "x"))
        pin.forwardKinematics(model, data, q_pin)
        pin.updateGeometryPlacements(model, data, self.visual_model, self._visual_data)
        out = {name: NodePose(M.homogeneous) for name, M in zip(self.visual_names, self._visual_data.oMg)}
        out[EE] = NodePose(pin.updateFramePlacement(model, data, usm.ee_frame_id).homogeneous)
        scale = newtons_per_metre or self.style.live_min_thrust / self.style.arrow_length
        u_T = np.zeros(self.n_thrusters) if u_T is None else np.asarray(u_T, dtype=float)
        if u_T.shape != (self.n_thrusters,):
            raise UsmError(f"u_T: expected {self.n_thrusters} thruster inputs, got shape {u_T.shape}")
        for k, ((joint, point, direction, radius), u) in enumerate(zip(self._thrusters, u_T)):
            push = direction if u >= 0 else -direction
            M = data.oMi[joint]
            origin = M.act(point + radius * push)
            R = M.rotation @ rotation_taking_y_to(push)
            length = max(abs(u) / scale, 1e-6)  # a zero scale would make the node's matrix singular
            # An arrow shorter than its head shrinks whole, so zero thrust draws nothing.
            thin = min(1.0, length / self.style.arrow_head)
            out[f"{THRUSTERS}/{k}"] = NodePose(homogeneous(R, origin))
            out[f"{THRUSTERS}/{k}/shaft"] = NodePose(np.eye(4), (thin, length, thin))
            out[f"{THRUSTERS}/{k}/head"] = NodePose(homogeneous(np.eye(3), [0.0, length, 0.0]), (thin, thin, thin))
        if eta_ee_d is not None:
            eta = np.asarray(eta_ee_d, dtype=float)
            out[EE_REFERENCE] = NodePose(homogeneous(rotation_from_euler_xyz(eta[3:6]), eta[:3]))
        if self.valve is not None and valve_angle is not None:
            R_turn = pin.AngleAxis(float(valve_angle), self.valve.axis).toRotationMatrix()
            out[VALVE] = NodePose(homogeneous(R_turn @ rotation_taking_y_to(self.valve.axis), self.valve.centre))
        return out


@dataclass(frozen=True, eq=False)
class RunFrames:
    """A run as animation frames: the input of a replay.

    Attributes:
        times: Frame times (F,) [s].
        poses: Node path -> its pose at every frame (F entries).
        ee_path: End-effector positions (F, 3) [m].
        reference_path: Reference positions (F, 3) [m], or ``None``.
        trail_times: When each trail piece appears (P,) [s].
        trail_points: The points of each piece (P lists of (k, 3)) [m].
        newtons_per_metre: Thrust arrow scale [N/m].
        title: One line naming the run.
    """

    times: np.ndarray
    poses: dict[str, list[NodePose]]
    ee_path: np.ndarray
    reference_path: np.ndarray | None
    trail_times: np.ndarray
    trail_points: list[np.ndarray]
    newtons_per_metre: float
    title: str


def frame_indices(t: np.ndarray, max_fps: float) -> np.ndarray:
    """Indices of the samples ``t`` [s] kept for at most ``max_fps`` frames per
    simulated second, first and last always included."""
    if t.size < 2:
        return np.arange(t.size)
    dt = float(np.median(np.diff(t)))
    # The tolerance keeps a stride of exactly 4 (100 samples/s at 25 fps) from rounding up to 5.
    stride = max(1, int(math.ceil(1.0 / (max_fps * dt) - 1e-9))) if dt > 0 else 1
    idx = np.arange(0, t.size, stride)
    return idx if idx[-1] == t.size - 1 else np.append(idx, t.size - 1)


def model_of(result) -> UsmModel:
    """The robot a saved run was simulated with, rebuilt from its metadata.

    Raises:
        ResultFileError: the metadata does not name a robot this installation has.
    """
    import usm_dyn

    try:
        described = result.meta["model"]
        variant = described.get("variant", "custom")
        if variant != "custom":
            usm = usm_dyn.load(variant)
        else:
            usm = UsmModel.from_chain((described["links"], described["joint_axes"]))
    except (KeyError, TypeError, AttributeError) as exc:
        raise ResultFileError(f"the run's metadata does not describe its robot ({exc})") from exc
    except UsmError as exc:
        raise ResultFileError(f"cannot rebuild the run's robot: {exc}") from exc
    if usm.layout.size != result.layout.size:
        raise ResultFileError(f"the run has {result.layout.n_joints} joints but variant {variant!r} has {usm.n_joints}")
    return usm


def surroundings(contact: list[dict] | None, ee_start: np.ndarray) -> tuple[ValveGeometry | None, WallGeometry | None]:
    """The valve and the wall of a contact description (``Contact.describe()``, spec §6).

    Args:
        contact: The contact terms' descriptions (``None``: none).
        ee_start: End-effector position at the start of the run [m]. The valve
            turns with the end-effector (thesis 2.6.1), so it is drawn where
            the end-effector holds it then.
    """
    valve = wall = None
    for term in contact or []:
        if term["type"] == "valve":
            valve = ValveGeometry(np.array(ee_start, dtype=float), _unit(term["axis"]))
        elif term["type"] == "wall":
            wall = WallGeometry(np.asarray(term["point"], dtype=float).reshape(3), _unit(term["normal"]))
    return valve, wall


def surroundings_of(result, usm: UsmModel) -> tuple[ValveGeometry | None, WallGeometry | None]:
    """The valve and the wall of a saved run (its metadata's ``contact``).

    Raises:
        ResultFileError: the contact metadata is malformed.
    """
    try:
        return surroundings(result.meta.get("contact"), usm.ee_placement(result.x[0]).translation)
    except (KeyError, TypeError, ValueError) as exc:
        raise ResultFileError(f"the run's contact metadata is malformed ({exc})") from exc


def _unit(v) -> np.ndarray:
    v = np.asarray(v, dtype=float).reshape(3)
    n = np.linalg.norm(v)
    if not np.isfinite(n) or n == 0:
        raise ValueError(f"expected a non-zero direction, got {v.tolist()}")
    return v / n


def run_title(result) -> str:
    """``scenario, controller`` of a saved run, for captions."""
    meta = result.meta
    parts = [str(meta.get("scenario", "run"))]
    controller, outer = meta.get("controller"), meta.get("outer_loop")
    name = next((part.get("name") for part in (outer, controller) if isinstance(part, dict) and part.get("name")), None)
    if name:
        parts.append(str(name))
    if meta.get("stuck"):
        parts.append("stuck valve")
    return ", ".join(parts) + f", {float(result.t[-1]):g} s"


def run_frames(result, scene: SceneModel) -> RunFrames:
    """Every node's pose over a saved run, thinned to the style's frame rate.

    Args:
        result: A run (:class:`usm_dyn.simulation.result.SimulationResult`).
        scene: The scene of its robot.

    Raises:
        ResultFileError: a signal the scene needs has the wrong shape.
    """
    style = scene.style
    idx = frame_indices(result.t, style.max_fps)
    sig = result.signals
    u_T = _signal(sig, "u_T", (scene.n_thrusters,))
    eta_d = _signal(sig, "eta_ee_d", (6,))
    angle = _signal(sig, "valve_angle", ())
    peak = float(np.max(np.abs(u_T))) if u_T is not None and u_T.size else 0.0
    # A run without thrust draws no arrows; any positive scale will do.
    scale = style.newtons_per_metre or (peak if peak > 0 else style.live_min_thrust) / style.arrow_length
    poses: dict[str, list[NodePose]] = {}
    for k in idx:
        now = scene.poses(
            result.x[k],
            None if u_T is None else u_T[k],
            None if eta_d is None else eta_d[k],
            None if angle is None else float(angle[k]),
            newtons_per_metre=scale,
        )
        for name, pose in now.items():
            poses.setdefault(name, []).append(pose)
    times = result.t[idx].astype(float)
    ee_path = np.array([p.T[:3, 3] for p in poses[EE]])
    pieces = np.array_split(np.arange(times.size), min(style.trail_pieces, max(times.size - 1, 1)))
    # Each piece starts at its predecessor's last frame, so the trail has no gaps,
    # and appears once the run has reached its end.
    trail_points = [ee_path[max(p[0] - 1, 0) : p[-1] + 1] for p in pieces]
    trail_times = np.array([times[p[-1]] for p in pieces])
    return RunFrames(
        times=times,
        poses=poses,
        ee_path=ee_path,
        reference_path=None if eta_d is None else eta_d[idx, :3].astype(float),
        trail_times=trail_times,
        trail_points=trail_points,
        newtons_per_metre=scale,
        title=run_title(result),
    )


def _signal(signals, name: str, shape: tuple) -> np.ndarray | None:
    if name not in signals:
        return None
    value = np.asarray(signals[name], dtype=float)
    if value.shape[1:] != shape:
        raise ResultFileError(f"signal {name!r}: expected rows of shape {shape}, got {value.shape[1:]}")
    if not np.all(np.isfinite(value)):
        raise ResultFileError(f"signal {name!r} has non-finite values")
    return value


def visual_model(usm: UsmModel) -> pin.GeometryModel:
    """Pinocchio's visual geometry of the robot's URDF (its ``<visual>`` elements)."""
    try:
        return pin.buildGeomFromUrdfString(usm.pin_model, usm.urdf_text, pin.GeometryType.VISUAL)
    except (RuntimeError, ValueError) as exc:
        raise UsmError(f"cannot read the visuals of {usm.urdf_source}: {exc}") from exc

"""Chorus data as Rerun data: joint positions beside their targets, the robot in 3D, the base pose, the
cameras, the scene's objects and the task's events, on a recording stream. Knows no source: a dataset,
a recording and the live bus all come through here, as messages or as episode arrays."""

from __future__ import annotations

from collections import Counter
from typing import Sequence

import numpy as np
import rerun as rr

from geometry.rotations import quat_to_matrix
from schemas.messages import (BaseVelocity, CameraFrame, Intrinsics, LegTargets, Message, PolicyCommand, Pose,
                              RobotState, SceneState, TaskEvent, UpperBodyTargets)
from schemas.robot_spec import RobotSpec
from view import entities
from view.columns import ColumnBatcher
from robots.kinematics import RobotModel, Shape
from view.timing import When

BASE_FIELDS = ("vx", "vy", "yaw_rate", "move")
DEPTH_METER = {"depth32f": 1.0, "depth16mm": 1000.0}  # image units per metre
DEPTH_COLORMAP = "turbo"
DEPTH_SHOWN_M = 4.0
AXIS_LENGTH_M = 0.08
IMAGE_PLANE_M = 0.15  # how far in front of a camera the 3D view draws its image
EVENT_LEVELS = {"success": "INFO", "failure": "WARN", "episode_end": "INFO", "episode_start": "INFO", "stage": "INFO"}


def quaternion_xyzw(wxyz: np.ndarray) -> np.ndarray:
    """Chorus and MuJoCo write quaternions w x y z; Rerun reads x y z w."""
    return np.roll(np.asarray(wxyz, dtype=np.float64), -1, axis=-1)


def event_text(episode: int, task: str, kind: str, stage: str | None, success: bool | None) -> str:
    words = [f"episode {episode} {task}: {kind}"]
    if stage:
        words.append(stage)
    if success is not None:
        words.append("success" if success else "no success")
    return " ".join(words)


def _shape_archetype(kind: str, shapes: list[Shape]) -> rr.AsComponents:
    positions = np.stack([s.position for s in shapes])
    quaternions = quaternion_xyzw(np.stack([s.quaternion_wxyz for s in shapes]))
    sizes = np.stack([s.size for s in shapes])
    colors = np.clip(np.stack([s.rgba for s in shapes]) * 255, 0, 255).astype(np.uint8)
    solid = "solid"
    if kind == "boxes":
        return rr.Boxes3D(half_sizes=sizes, centers=positions, quaternions=quaternions, colors=colors, fill_mode=solid)
    if kind in ("spheres", "ellipsoids"):
        half = np.repeat(sizes[:, :1], 3, axis=1) if kind == "spheres" else sizes
        return rr.Ellipsoids3D(half_sizes=half, centers=positions, quaternions=quaternions, colors=colors, fill_mode=solid)
    # MuJoCo centres capsules and cylinders on their position, along their z, with half-length size[1].
    if kind == "cylinders":
        return rr.Cylinders3D(lengths=2 * sizes[:, 1], radii=sizes[:, 0], centers=positions, quaternions=quaternions,
                              colors=colors, fill_mode=solid)
    axes = np.stack([quat_to_matrix(s.quaternion_wxyz)[:, 2] for s in shapes])
    starts = positions - axes * sizes[:, 1:2]  # Rerun's capsule starts at its translation and runs along +z
    return rr.Capsules3D(lengths=2 * sizes[:, 1], radii=sizes[:, 0], translations=starts, quaternions=quaternions,
                         colors=colors, fill_mode=solid)


class ViewLogger:
    """Writes to ``rec``; ``flush`` sends what is batched (call it now and then, and at the end)."""

    def __init__(self, rec: rr.RecordingStream, spec: RobotSpec, robot: RobotModel) -> None:
        self.rec = rec
        self.spec = spec
        self.robot = robot
        self.columns = ColumnBatcher(rec)
        self.logged: Counter[str] = Counter()  # what was logged, by kind: the CLI's summary
        self._intrinsics: dict[str, tuple[int, int, float, float, float, float]] = {}
        self._scene_objects: set[str] = set()
        self._upper_names = [spec.joint_names[i] for i in spec.upper_body_indices]
        self._leg_names = [spec.joint_names[i] for i in spec.leg_indices]

    # -- once ---------------------------------------------------------------------------------------------

    def log_static(self) -> None:
        """What does not change: axes of the world, the robot's shapes, the series' names."""
        rec = self.rec
        rec.log(entities.WORLD, rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
        rec.log(entities.BASE, rr.TransformAxes3D(AXIS_LENGTH_M * 2), static=True)
        groups: dict[tuple[str, str], list[Shape]] = {}
        for shape in self.robot.shapes():
            groups.setdefault((shape.body, shape.kind), []).append(shape)
        for (body, kind), shapes in groups.items():
            rec.log(entities.body_geometry(body, kind), _shape_archetype(kind, shapes), static=True)
        for name in self.spec.joint_names:
            rec.log(entities.joint_position(name), rr.SeriesLines(names="position"), static=True)
            rec.log(entities.joint_target(name), rr.SeriesLines(names="target", widths=1.0), static=True)

    # -- arrays ---------------------------------------------------------------------------------------------

    def joint_positions(self, names: Sequence[str], values: np.ndarray, when: When) -> None:
        for name, value in zip(names, values):
            self.columns.scalar(entities.joint_position(name), when, value)
        self.logged["joint positions"] += 1

    def joint_targets(self, names: Sequence[str], values: np.ndarray, when: When) -> None:
        for name, value in zip(names, values):
            self.columns.scalar(entities.joint_target(name), when, value)
        self.logged["joint targets"] += 1

    def robot_pose(self, positions: np.ndarray, when: When,
                   world_T_base: tuple[np.ndarray, np.ndarray] | None = None) -> None:
        """Every body of the robot at joint ``positions`` (the full spec vector)."""
        if world_T_base is not None:
            self.columns.pose(entities.BASE, when, world_T_base[0], quat_to_matrix(world_T_base[1]))
        poses = self.robot.forward(positions, world_T_base)
        for name, position, rotation in zip(poses.names, poses.positions, poses.rotations):
            self.columns.pose(entities.body(name), when, position, rotation)
        self.logged["robot poses"] += 1

    def camera_poses_from_model(self, cameras: Sequence[str], when: When) -> None:
        """These cameras where the last ``robot_pose`` put them (for data that did not record their poses)."""
        poses = self.robot.camera_poses()
        for name, position, rotation in zip(poses.names, poses.positions, poses.rotations):
            if name in cameras:
                self.columns.pose(entities.camera(name), when, position, rotation)

    def base_command(self, values: np.ndarray, when: When) -> None:
        """vx, vy, yaw rate, move (1 walks, 0 stands)."""
        for field, value in zip(BASE_FIELDS, values):
            self.columns.scalar(entities.base_command(field), when, value)
        self.logged["base commands"] += 1

    def camera(self, name: str, image: np.ndarray, encoding: str, when: When, intrinsics: Intrinsics | None = None,
               world_T_camera: Pose | None = None) -> None:
        """An RGB or depth image; with intrinsics (and a pose) it is also drawn in 3D where it was taken."""
        height, width = image.shape[:2]
        if intrinsics is None:
            intrinsics = self._spec_intrinsics(name, width, height)
        when.set_on(self.rec)
        if intrinsics is not None:
            key = (intrinsics.width, intrinsics.height, intrinsics.fx, intrinsics.fy, intrinsics.cx, intrinsics.cy)
            if self._intrinsics.get(name) != key:  # logged again only when they change
                self._intrinsics[name] = key
                self.rec.log(entities.camera(name), rr.Pinhole(
                    image_from_camera=[[key[2], 0, key[4]], [0, key[3], key[5]], [0, 0, 1]],
                    resolution=[key[0], key[1]], camera_xyz=rr.ViewCoordinates.RDF,
                    image_plane_distance=IMAGE_PLANE_M))
        if world_T_camera is not None:
            self.columns.pose(entities.camera(name), when, world_T_camera.position,
                              quat_to_matrix(world_T_camera.orientation))
        if encoding in DEPTH_METER:
            meter = DEPTH_METER[encoding]
            # Pixels beyond the room (the renderer's far plane) would be drawn in 3D metres away, and the
            # 3D view would frame them instead of the robot: shown as no return (0).
            shown = np.where(image > DEPTH_SHOWN_M * meter, 0, image).astype(image.dtype)
            self.rec.log(entities.camera_image(name), rr.DepthImage(shown, meter=meter, colormap=DEPTH_COLORMAP))
        else:
            self.rec.log(entities.camera_image(name), rr.Image(image, color_model="RGB"))
        self.logged[f"camera {name}"] += 1

    def _spec_intrinsics(self, name: str, width: int, height: int) -> Intrinsics | None:
        camera = next((c for c in self.spec.cameras if c.name == name), None)
        if camera is None:
            return None
        focal = height / 2 / np.tan(np.deg2rad(camera.fovy_deg) / 2)  # MuJoCo's square pixels
        return Intrinsics(width=width, height=height, fx=focal, fy=focal, cx=width / 2, cy=height / 2)

    def event(self, text: str, level: str, when: When) -> None:
        when.set_on(self.rec)
        self.rec.log(entities.EVENTS, rr.TextLog(text, level=level))
        self.logged["events"] += 1

    def scene_object(self, name: str, position: np.ndarray, quaternion_wxyz: np.ndarray, when: When) -> None:
        """A task object or landmark (simulation only)."""
        if name not in self._scene_objects:
            self._scene_objects.add(name)
            self.rec.log(entities.scene_object(name), rr.TransformAxes3D(AXIS_LENGTH_M), static=True)
        self.columns.pose(entities.scene_object(name), when, position, quat_to_matrix(quaternion_wxyz))

    # -- messages -------------------------------------------------------------------------------------------

    def message(self, message: Message, when: When) -> bool:
        """Log one bus message; False for a type the view does not show (clock ticks, teleop commands...)."""
        if isinstance(message, RobotState):
            self.joint_positions(self.spec.joint_names, message.position, when)
            truth = message.ground_truth
            base = (truth.world_T_base.position, truth.world_T_base.orientation) if truth is not None else None
            self.robot_pose(message.position, when, base)
        elif isinstance(message, UpperBodyTargets):
            self.joint_targets(self._upper_names, message.position, when)
        elif isinstance(message, LegTargets):
            self.joint_targets(self._leg_names, message.position, when)
        elif isinstance(message, PolicyCommand):
            # What the policy asks; the controller's UpperBodyTargets are what reaches the joints.
            for name, value in zip(self._upper_names, message.upper_body):
                self.columns.scalar(entities.joint_policy_target(name), when, value)
            self.logged["policy commands"] += 1
        elif isinstance(message, BaseVelocity):
            command = message.command
            self.base_command(np.array([command.vx, command.vy, command.yaw_rate, float(command.move)]), when)
        elif isinstance(message, CameraFrame):
            self.camera(message.camera, message.image, message.encoding, when, message.intrinsics,
                        message.world_T_camera)
        elif isinstance(message, TaskEvent):
            self.event(event_text(message.episode, message.task, message.kind, message.stage, message.success),
                       EVENT_LEVELS[message.kind], when)
        elif isinstance(message, SceneState):
            for name, pose in message.objects.items():
                self.scene_object(name, pose.position, pose.orientation, when)
        else:
            return False
        return True

    def flush(self) -> None:
        self.columns.flush()

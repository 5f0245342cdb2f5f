"""Reach and touch (the fixed-base robot on its shelf): the smallest task a camera policy can learn in a
few CPU minutes, to guard the learning pipeline end to end.

Scene (world frame: the robot's pelvis at (0, 0, 0.995), facing +x, its left at +y):
- The dishwasher task's table (top at z = 0.87, near edge at x = 0.32, 0.60 deep, 0.80 wide), with
  nothing on it but the target.
- A bright red target: a flat disc 5 cm across and 1 cm tall, lying on the table top in front of the
  right shoulder (centre x in 0.36 .. 0.46, y in -0.34 .. -0.08), a new place each episode. It is a
  mocap body: it stays exactly where reset put it, whatever touches it, and it collides with the hands
  only (a disc fixed in place has nothing to say to the table).
- The range is what the right hand reaches with its fingertips on the disc (its resting orientation
  pitched down; by the controller's IK a centimetre further out, at the far corners, the stretched arm
  stops above it) and what the head camera sees whole: at the default head pose (pitch 0.7, looking
  down at the table) every place is in the image, and from y = -0.35 outwards the resting right hand
  would hide part of the disc. A hand that always comes down on the middle of the range, wherever the
  target is, touches it in about a sixth of the episodes (15-22 %, by the scripted hand's pose there).

Stages (from physics state only):
- touch: a geom of the right hand is in contact with the target.
- then success. No failure: the episode's time limit ends an episode without a touch.
"""

from __future__ import annotations

from typing import ClassVar

import mujoco
import numpy as np

from sim_service.tasks import dishwasher as dw
from sim_service.tasks import scene_utils as su
from sim_service.tasks.base import StageEvent, Task

# -- layout (metres, world frame) -----------------------------------------------------------------------
TARGET_RADIUS, TARGET_HALF_HEIGHT = 0.025, 0.005
TARGET_RGBA = (0.95, 0.05, 0.05, 1.0)
TARGET_X = (0.36, 0.46)
TARGET_Y = (-0.34, -0.08)
TARGET_Z = dw.TABLE_TOP_Z + TARGET_HALF_HEIGHT  # its centre, resting on the table top
# Only the hands (contype 4, see scene_utils) meet the target: it has no contype of its own.
HANDS_ONLY = {"contype": 0, "conaffinity": 4}


class ReachTask(Task):
    name: ClassVar[str] = "reach"
    variant: ClassVar[str] = "shelf"
    stages: ClassVar[tuple[str, ...]] = ("touch",)
    episode_s: ClassVar[float | None] = 8.0  # the scripted operator touches within 1-3 s (4.5 at the far corners)

    scene_bodies = ("target",)

    # -- scene --------------------------------------------------------------------------------------------

    def add_to_scene(self, scene: mujoco.MjSpec) -> None:
        wood, leg = (0.62, 0.47, 0.32, 1), (0.3, 0.25, 0.2, 1)
        table = scene.worldbody.add_body(name="table", pos=[dw.TABLE_EDGE_X + dw.TABLE_DEPTH / 2, 0, 0])
        su.add_box(table, "table_top", [0, 0, dw.TABLE_TOP_Z - dw.TABLE_THICKNESS / 2],
                   [dw.TABLE_DEPTH / 2, dw.TABLE_WIDTH / 2, dw.TABLE_THICKNESS / 2], wood, friction=dw.TABLE_FRICTION)
        leg_z = (dw.TABLE_TOP_Z - dw.TABLE_THICKNESS) / 2
        for sx in (-1, 1):
            for sy in (-1, 1):
                su.add_box(table, None, [sx * (dw.TABLE_DEPTH / 2 - 0.04), sy * (dw.TABLE_WIDTH / 2 - 0.04), leg_z],
                           [0.025, 0.025, leg_z], leg, solid=False)

        target = scene.worldbody.add_body(name="target", mocap=True,
                                          pos=[np.mean(TARGET_X), np.mean(TARGET_Y), TARGET_Z])
        geom = target.add_geom(name="target", type=su.CYLINDER, size=[TARGET_RADIUS, TARGET_HALF_HEIGHT, 0],
                               rgba=list(TARGET_RGBA))
        geom.contype, geom.conaffinity = HANDS_ONLY["contype"], HANDS_ONLY["conaffinity"]

        # From the robot's right, where the touching hand is in front of the body.
        su.add_third_person_camera(scene, pos=[0.6, -1.3, 1.5], target=[0.4, -0.2, 0.92])

    def bind(self, model: mujoco.MjModel, data: mujoco.MjData) -> None:
        self.target_body = model.body("target").id
        self.target_mocap = model.body_mocapid[self.target_body]
        self.target_geoms = frozenset([model.geom("target").id])
        self.right_hand = su.hand_geoms(model, self.spec)["right_hand"]
        self.head_camera = model.camera("head_camera").id
        self.head_aspect = su.camera_aspect(self.spec, "head_camera")
        self.start_episode()

    # -- episode ------------------------------------------------------------------------------------------

    def reset(self, model: mujoco.MjModel, data: mujoco.MjData, rng: np.random.Generator) -> dict[str, float | int | str | bool]:
        self.start_episode()
        x, y = rng.uniform(*TARGET_X), rng.uniform(*TARGET_Y)
        data.mocap_pos[self.target_mocap] = [x, y, TARGET_Z]
        mujoco.mj_forward(model, data)
        return {"target_x": float(x), "target_y": float(y)}

    # -- stage detectors ----------------------------------------------------------------------------------

    def _touch(self, model, data) -> dict | None:
        for _, hand_geom, other in su.contacts_of(data, self.right_hand):
            if other in self.target_geoms:
                return {"hand": "right_hand", "geom": model.geom(hand_geom).name}
        return None

    def update(self, model: mujoco.MjModel, data: mujoco.MjData) -> list[StageEvent]:
        return self.sequence_stages(model, data, (self._touch,), dict, None)

    # -- for tests and renders ----------------------------------------------------------------------------

    def target_in_head_view(self, model: mujoco.MjModel, data: mujoco.MjData, margin: float = 0.0) -> bool:
        """The target's whole top face (its centre and rim) inside the head camera's image."""
        centre = data.xpos[self.target_body] + [0.0, 0.0, TARGET_HALF_HEIGHT]
        rim = [centre + TARGET_RADIUS * np.array([np.cos(a), np.sin(a), 0.0]) for a in np.arange(4) * np.pi / 2]
        return all(su.in_camera_view(model, data, self.head_camera, p, self.head_aspect, margin) for p in [centre, *rim])

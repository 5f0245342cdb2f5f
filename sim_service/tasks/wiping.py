"""Whiteboard wiping (the free-standing robot).

Scene (world frame: the robot starts near the origin, pelvis at z = 0.985, facing +x, its left at +y):
- A small stand to the robot's right (top 0.30 x 0.24 m at z = 0.85, centred at x = 0.08, y = -0.50)
  with an eraser on it: a felt block 15 x 6 x 2.5 cm, felt face down, with a bridge handle on top (a bar
  13 x 1.5 x 1.2 cm on two posts, 3 cm of clear gap under it, room for the fingers), 0.1 kg. At the
  start it is outside the head camera's view; the head has to turn right and look down (e.g. yaw -1.0,
  pitch 0.6) to see it.
- A whiteboard to the robot's left, 1.3 m away: a vertical board 1.2 m wide and 0.8 m tall (z 0.8 to
  1.6), its writing face in the plane y = 1.30 looking towards -y. On it a region of "ink", 12 x 6 cells
  of 4 cm (0.48 x 0.24 m, centred at x = 0, z = 1.15): thin visual-only boxes on the face.
- The standing spot in front of the board: (0, 0.78), facing +y: 0.52 m from the pelvis to the face,
  so the hands at the default pose (fingertips 0.48 m ahead) stay clear of it. From there one hand
  reaches (palm 8 cm off the face, by IK) its own half of the ink and the middle, the rest after a
  side step, which the walk tolerance leaves room for.

Ink rule (physical, checked after every control tick): the eraser wipes where it presses. When the
eraser touches the board with a total normal force of at least 1 N, the contact patch is the convex
hull, in the board's plane, of this tick's eraser-board contact points (MuJoCo's box-box collider puts
them at the corners of the touching area, so a flat press gives the whole face and an edge gives a
segment); every cell whose centre lies within 5 mm of that patch is cleared (alpha 0) and counted. The
cells left go out with the scene's poses (SceneState, ``ink_<k>``): what a person at the robot sees.

Stages (from physics state only; each once, in order):
- move_head: the eraser's centre is inside the head camera's image.
- pickup: the eraser's lowest corner is >= 3 cm above the stand's top and it touches a hand and
  nothing fixed to the world.
- walk: the robot's base (the spec's base frame) is within 0.25 m (horizontally) of the standing spot.
- wiping: >= 80 % of the ink cells are cleared.
- then success. An eraser on the floor (centre below z = 0.2) is a failure, and so is a fallen robot (its
  base below z = 0.6: the legs are walked by a policy, which can fall).

Reset randomises the robot's base (x, y within +-5 cm, yaw within +-0.15 rad, through its free joint)
and the eraser's place on the stand (+-4 cm, +-3 cm, yaw +-0.4 rad).
"""

from __future__ import annotations

from typing import ClassVar

import mujoco
import numpy as np

from geometry.rotations import yaw_quat
from schemas.robot_spec import RobotSpec
from sim_service.tasks import scene_utils as su
from sim_service.tasks.base import StageEvent, Task

# -- layout (metres, world frame) -----------------------------------------------------------------------
STAND_CENTER_XY = np.array([0.08, -0.50])
STAND_TOP_Z = 0.85
STAND_HALF = (0.15, 0.12, 0.02)  # the top slab

ERASER_HALF = np.array([0.075, 0.03, 0.0125])  # the felt block: 15 x 6 x 2.5 cm
# A bridge handle, what a hand hooks its fingers under: a bar on a post at each end, the gap under it
# wide enough for the curled fingers (1.7 cm thick) to slide in with room to spare.
HANDLE_GAP = 0.03
HANDLE_HALF = np.array([0.065, 0.0075, 0.006])  # the bar
POST_HALF = np.array([0.005, 0.0075, HANDLE_GAP / 2])
HANDLE_Z = ERASER_HALF[2] + HANDLE_GAP + HANDLE_HALF[2]  # the bar's centre above the block's
ERASER_MASS, HANDLE_MASS, POST_MASS = 0.08, 0.01, 0.005
ERASER_FRICTION = 0.8  # felt and plastic: the hand's 1.0 wins against fingers, the board's applies there
# Contact stiffness of the eraser's parts: MuJoCo's solref time constant, in physics steps (damping ratio
# 1), with a mixing weight that makes it govern every contact they take part in. At the default time
# constant (0.02 s) a body this light is soft: the fork's 20-30 N squeeze in the turn to wiping sank the
# fingers 6-9 mm into the handle, until the eraser slid through them and past its own posts. Two steps
# (0.004 s at the robot's 2 ms) is the stiffest a contact can be made and stay stable; the handle then
# gives under 0.5 mm.
ERASER_SOLREF_STEPS = 2
ERASER_SOLMIX = 100.0

BOARD_FACE_Y = 1.30  # the writing face; the board extends to +y behind it
BOARD_CENTER_XZ = np.array([0.0, 1.20])
BOARD_HALF = (0.60, 0.01, 0.40)
BOARD_FRICTION = 0.4  # felt on a whiteboard
INK_COLS, INK_ROWS, INK_CELL = 12, 6, 0.04
INK_CENTER_XZ = np.array([0.0, 1.15])
STANDING_SPOT = np.array([0.0, 0.78])  # 0.52 m from the face: the hands at the default pose stay clear

# Training ranges of the randomisation.
BASE_XY, BASE_YAW = 0.05, 0.15
ERASER_DX, ERASER_DY, ERASER_YAW = 0.04, 0.03, 0.4
OOD_ERASER_DX = (0.05, 0.08)  # out of distribution: just past the training range, along the stand

# -- stage and ink thresholds ---------------------------------------------------------------------------
LIFT_HEIGHT = 0.03
WALK_TOLERANCE = 0.25
WIPED_FRACTION = 0.8
PRESS_FORCE = 1.0  # N, summed over the eraser-board contacts
PATCH_GROWTH = 0.005
DROPPED_Z = 0.2
FALLEN_BASE_Z = 0.6  # the pelvis stands at 0.985 m; below this the robot is on the ground


def ink_cell_centers() -> np.ndarray:
    """(rows * cols, 2) cell centres in the board's plane, as world (x, z), row-major from the bottom."""
    us = (np.arange(INK_COLS) - (INK_COLS - 1) / 2) * INK_CELL + INK_CENTER_XZ[0]
    vs = (np.arange(INK_ROWS) - (INK_ROWS - 1) / 2) * INK_CELL + INK_CENTER_XZ[1]
    return np.array([(u, v) for v in vs for u in us])


class WipingTask(Task):
    name: ClassVar[str] = "wiping"
    variant: ClassVar[str] = "free"
    stages: ClassVar[tuple[str, ...]] = ("move_head", "pickup", "walk", "wiping")

    scene_bodies = ("eraser",)
    scene_sites = ("standing_spot",)

    def __init__(self, spec: RobotSpec, out_of_distribution: bool = False) -> None:
        """``out_of_distribution`` puts the eraser just past its training range along the stand."""
        super().__init__(spec, out_of_distribution)
        self.cells = ink_cell_centers()

    # -- scene --------------------------------------------------------------------------------------------

    def add_to_scene(self, scene: mujoco.MjSpec) -> None:
        grey, dark, white, ink_rgba = (0.55, 0.55, 0.58, 1), (0.25, 0.25, 0.28, 1), (0.96, 0.96, 0.97, 1), (0.1, 0.15, 0.55, 1)
        stand = scene.worldbody.add_body(name="eraser_stand", pos=[*STAND_CENTER_XY, 0])
        su.add_box(stand, "stand_top", [0, 0, STAND_TOP_Z - STAND_HALF[2]], STAND_HALF, grey, friction=0.5)
        su.add_box(stand, None, [0, 0, (STAND_TOP_Z - 2 * STAND_HALF[2]) / 2],
                   [0.03, 0.03, (STAND_TOP_Z - 2 * STAND_HALF[2]) / 2], dark, solid=False)

        eraser = scene.worldbody.add_body(name="eraser", pos=[*STAND_CENTER_XY, STAND_TOP_Z + ERASER_HALF[2]])
        eraser.add_freejoint(name="eraser")
        geom = eraser.add_geom(name="eraser", type=su.BOX, size=list(ERASER_HALF), mass=ERASER_MASS,
                               rgba=[0.15, 0.3, 0.75, 1])
        geom.friction = [ERASER_FRICTION, 0.01, 0.0005]
        geom.condim = 4
        handle = [eraser.add_geom(name="eraser_handle", type=su.BOX, pos=[0, 0, HANDLE_Z], size=list(HANDLE_HALF),
                                  mass=HANDLE_MASS, rgba=[0.1, 0.1, 0.12, 1])]
        for k, sx in enumerate((-1, 1)):
            handle.append(eraser.add_geom(name=f"eraser_post_{k}", type=su.BOX, size=list(POST_HALF), mass=POST_MASS,
                                          pos=[sx * (HANDLE_HALF[0] - POST_HALF[0]), 0, ERASER_HALF[2] + POST_HALF[2]],
                                          rgba=[0.1, 0.1, 0.12, 1]))
        for part in handle:
            part.friction = [ERASER_FRICTION, 0.01, 0.0005]
            part.condim = 4
        for part in (geom, *handle):
            part.solref, part.solmix = [ERASER_SOLREF_STEPS * scene.option.timestep, 1.0], ERASER_SOLMIX
        # The felt, drawn on the bottom face (visual only).
        felt = eraser.add_geom(type=su.BOX, pos=[0, 0, -ERASER_HALF[2] + 0.002], size=[ERASER_HALF[0], ERASER_HALF[1], 0.0025],
                               rgba=[0.3, 0.3, 0.3, 1], mass=0)
        felt.contype, felt.conaffinity, felt.group = 0, 0, 1

        board_y = BOARD_FACE_Y + BOARD_HALF[1]
        board = scene.worldbody.add_body(name="whiteboard", pos=[BOARD_CENTER_XZ[0], board_y, BOARD_CENTER_XZ[1]])
        su.add_box(board, "whiteboard", [0, 0, 0], BOARD_HALF, white, friction=BOARD_FRICTION)
        su.add_box(board, None, [0, 0.011, 0], [BOARD_HALF[0] + 0.02, 0.002, BOARD_HALF[2] + 0.02], dark, solid=False)
        for sx in (-1, 1):  # the legs of its easel
            su.add_box(board, None, [sx * (BOARD_HALF[0] - 0.05), 0.04, -BOARD_CENTER_XZ[1] / 2],
                       [0.02, 0.02, BOARD_CENTER_XZ[1] / 2], dark, solid=False)
        # Ink: just in front of the face (0.5 mm proud), slightly smaller than a cell so the grid shows.
        for k, (u, v) in enumerate(self.cells):
            su.add_box(board, f"ink_{k}", [u - BOARD_CENTER_XZ[0], -BOARD_HALF[1] - 0.0006, v - BOARD_CENTER_XZ[1]],
                       [INK_CELL / 2 - 0.002, 0.0005, INK_CELL / 2 - 0.002], ink_rgba, solid=False)
        scene.worldbody.add_site(name="standing_spot", pos=[*STANDING_SPOT, 0.001], size=[0.05, 0.05, 0.05], group=4)

        su.add_third_person_camera(scene, pos=[1.9, -1.5, 2.0], target=[0.0, 0.35, 0.9], fovy=60.0)

    def bind(self, model: mujoco.MjModel, data: mujoco.MjData) -> None:
        self.eraser_joint = model.joint("eraser").id
        self.eraser_body = model.body("eraser").id
        self.eraser_geom = model.geom("eraser").id
        self.eraser_geoms = frozenset([self.eraser_geom, model.geom("eraser_handle").id,
                                        model.geom("eraser_post_0").id, model.geom("eraser_post_1").id])
        self.board_geom = model.geom("whiteboard").id
        self.ink_geoms = np.array([model.geom(f"ink_{k}").id for k in range(len(self.cells))])
        self.ink_rgba = model.geom_rgba[self.ink_geoms].copy()
        self.hands = su.hand_geoms(model, self.spec)
        self.static = su.static_geoms(model)
        self.head_camera = model.camera("head_camera").id
        self.head_aspect = su.camera_aspect(self.spec, "head_camera")
        self.base_site = model.site(self.spec.base_frame or "pelvis_site").id
        self.base_joint = su.robot_free_joint(model, self.spec)
        if self.base_joint is None:
            raise ValueError("the wiping task needs the free-standing robot (a free joint at its root)")
        self._reset_progress(model)

    def _reset_progress(self, model: mujoco.MjModel) -> None:
        self.start_episode()
        self.cleared = np.zeros(len(self.cells), bool)
        model.geom_rgba[self.ink_geoms] = self.ink_rgba

    # -- episode ------------------------------------------------------------------------------------------

    def reset(self, model: mujoco.MjModel, data: mujoco.MjData, rng: np.random.Generator) -> dict[str, float | int | str | bool]:
        self._reset_progress(model)
        # The robot: its base a little off the origin, where the scene is laid out around it (the height
        # is the default pose's; set absolutely, so a second reset does not add up).
        adr = model.jnt_qposadr[self.base_joint]
        bx, by = rng.uniform(-BASE_XY, BASE_XY, size=2)
        byaw = rng.uniform(-BASE_YAW, BASE_YAW)
        data.qpos[adr:adr + 2] = [bx, by]
        data.qpos[adr + 3:adr + 7] = yaw_quat(byaw)
        data.qvel[model.jnt_dofadr[self.base_joint]:model.jnt_dofadr[self.base_joint] + 6] = 0.0
        # The eraser, felt down, somewhere on the stand.
        if self.out_of_distribution:
            dx = rng.choice([-1.0, 1.0]) * rng.uniform(*OOD_ERASER_DX)
        else:
            dx = rng.uniform(-ERASER_DX, ERASER_DX)
        dy = rng.uniform(-ERASER_DY, ERASER_DY)
        eyaw = rng.uniform(-ERASER_YAW, ERASER_YAW)
        su.set_free_pose(model, data, self.eraser_joint, [STAND_CENTER_XY[0] + dx, STAND_CENTER_XY[1] + dy,
                                                          STAND_TOP_Z + ERASER_HALF[2]], yaw_quat(eyaw))
        mujoco.mj_forward(model, data)
        return {"base_dx": float(bx), "base_dy": float(by), "base_yaw": float(byaw), "eraser_dx": float(dx),
                "eraser_dy": float(dy), "eraser_yaw": float(eyaw), "out_of_distribution": bool(self.out_of_distribution)}

    # -- ink ----------------------------------------------------------------------------------------------

    def wipe(self, model: mujoco.MjModel, data: mujoco.MjData) -> int:
        """Clear the cells under the eraser's contact patch on the board (see the module's rule);
        returns how many were newly cleared."""
        points, force = [], 0.0
        for i, _, other in su.contacts_of(data, self.eraser_geoms):
            if other == self.board_geom:
                points.append(data.contact.pos[i][[0, 2]])  # the face is a y-plane: (x, z) are its coordinates
                force += su.normal_force(model, data, i)
        if not points or force < PRESS_FORCE:
            return 0
        patch = su.convex_hull_2d(np.array(points))
        hit = (su.distance_to_polygon(self.cells, patch) <= PATCH_GROWTH) & ~self.cleared
        if hit.any():
            self.cleared |= hit
            model.geom_rgba[self.ink_geoms[hit], 3] = 0.0
        return int(hit.sum())

    def scene_marks(self, model: mujoco.MjModel, data: mujoco.MjData) -> dict[str, tuple[np.ndarray, np.ndarray]]:
        """The ink cells left on the board, ``ink_<k>`` (row-major from the bottom) at their centres on its face."""
        upright = np.array([1.0, 0.0, 0.0, 0.0])
        return {f"ink_{k}": (np.array([u, BOARD_FACE_Y, v]), upright)
                for k, (u, v) in enumerate(self.cells) if not self.cleared[k]}

    @property
    def cleared_fraction(self) -> float:
        return float(self.cleared.mean())

    # -- stage detectors ----------------------------------------------------------------------------------

    def eraser_lowest_z(self, data: mujoco.MjData) -> float:
        return su.box_lowest_z(data.xpos[self.eraser_body], data.xmat[self.eraser_body], ERASER_HALF)

    def eraser_in_head_view(self, model: mujoco.MjModel, data: mujoco.MjData) -> bool:
        return su.in_camera_view(model, data, self.head_camera, data.xpos[self.eraser_body], self.head_aspect)

    def _move_head(self, model, data) -> dict | None:
        return {} if self.eraser_in_head_view(model, data) else None

    def _pickup(self, model, data) -> dict | None:
        held = su.holding(data, self.eraser_geoms, self.hands, self.static)
        height = self.eraser_lowest_z(data) - STAND_TOP_Z
        if height >= LIFT_HEIGHT and held.hands and not held.supported:
            return {"hand": ",".join(sorted(held.hands)), "height": round(height, 4)}
        return None

    def base_distance_to_spot(self, data: mujoco.MjData) -> float:
        return float(np.linalg.norm(data.site_xpos[self.base_site][:2] - STANDING_SPOT))

    def _walk(self, model, data) -> dict | None:
        distance = self.base_distance_to_spot(data)
        return {"distance": round(distance, 4)} if distance <= WALK_TOLERANCE else None

    def outcome(self) -> dict[str, float]:
        return {"cleared": self.cleared_fraction}

    def _wiping(self, model, data) -> dict | None:
        return {"cleared": round(self.cleared_fraction, 4)} if self.cleared_fraction >= WIPED_FRACTION else None

    def update(self, model: mujoco.MjModel, data: mujoco.MjData) -> list[StageEvent]:
        self.wipe(model, data)  # the eraser wipes whatever stage the episode is at
        if data.site_xpos[self.base_site][2] < FALLEN_BASE_Z:
            failure = "robot fell"
        elif data.xpos[self.eraser_body][2] < DROPPED_Z:
            failure = "eraser on the floor"
        else:
            failure = None
        return self.sequence_stages(model, data, (self._move_head, self._pickup, self._walk, self._wiping),
                                    lambda: {"cleared": round(self.cleared_fraction, 4)}, failure)

"""Dishwasher loading (the fixed-base robot on its shelf).

Scene (world frame: the robot's pelvis at (0, 0, 0.995), facing +x, its left at +y):
- A table in front: top surface at z = 0.87 (12 cm below the pelvis, 14 cm below the palms at the
  default pose), its near edge at x = 0.32, 0.60 deep and 0.80 wide. At the default head pitch (0.3)
  the head camera sees its far half; the plate near the edge comes into view when the head tilts down
  (pitch 0.7), as it does when it tracks a hand.
- A thin plate on it (a disc 24 cm across, 1 cm thick, 0.3 kg, a free body), lying flat with its rim
  2-5 cm inside the near edge. A 1 cm disc flat on a table offers nothing to pinch: it has to be slid
  until its rim overhangs the edge (5-9 cm works), and then the curled index and middle fingers go
  under the rim and the thumb comes down on top (tests/test_sim_tasks.py does this with real physics).
- A dishwasher to the robot's right and lower: a cabinet (0.6 x 0.40 m, top at z = 0.78, centred at
  x = 0.28, y = -0.60) carrying a rack whose floor is at z = 0.80, with five dividers 8 cm tall, 4 cm
  apart, that make four slots in which a plate stands upright (its face towards +-y). At the default
  head pose the rack is far outside the head camera's view; turning the head right (head_yaw -1.0 to
  -1.2 rad) brings its centre into the image.

Stages (from physics state only; each once, in order):
- pickup: the plate's lowest point is >= 5 cm above the table top and it touches exactly one hand's
  geoms and nothing fixed to the world.
- handover: the plate is held by the other hand only (touches it, not the first hand, nothing static).
- insertion: the plate stands in a rack slot (centre between two adjacent dividers and within the
  slot's length, lowest point within 1.5 cm of the rack floor, face normal within 30 degrees of the
  slot normal), touches no hand, and has settled (speed < 0.1 m/s).
- then success. A plate on the floor (centre below z = 0.3) is a failure.
"""

from __future__ import annotations

from typing import ClassVar

import mujoco
import numpy as np

from schemas.robot_spec import RobotSpec
from sim_service.tasks import scene_utils as su
from sim_service.tasks.base import StageEvent, Task

# -- layout (metres, world frame) -----------------------------------------------------------------------
TABLE_TOP_Z = 0.87
TABLE_EDGE_X = 0.32  # the edge facing the robot: close enough that a pinch under an overhanging rim is in reach
TABLE_DEPTH, TABLE_WIDTH, TABLE_THICKNESS = 0.60, 0.80, 0.04

PLATE_RADIUS, PLATE_HALF_HEIGHT, PLATE_MASS = 0.12, 0.005, 0.3
# Glazed ceramic: 0.25 on a laminate table top (the table's friction, by priority), the hand's 1.0
# against fingers.
TABLE_FRICTION, PLATE_FRICTION = 0.25, 0.5

# Plate centre ranges. Training: the rim 2-5 cm inside the near edge, anywhere in front of the body.
TRAIN_X = (TABLE_EDGE_X + PLATE_RADIUS + 0.02, TABLE_EDGE_X + PLATE_RADIUS + 0.05)  # 0.46 .. 0.49
TRAIN_Y = (-0.15, 0.15)
# Out of distribution, "just outside": 1-5 cm further in, or 1-6 cm further out to a side.
OOD_X = (TRAIN_X[1] + 0.01, TRAIN_X[1] + 0.05)
OOD_ABS_Y = (TRAIN_Y[1] + 0.01, TRAIN_Y[1] + 0.06)

PALETTE = {
    "pink": (0.93, 0.55, 0.68, 1.0),
    "blue": (0.22, 0.42, 0.85, 1.0),
    "brown": (0.52, 0.33, 0.18, 1.0),
}
OOD_COLOURS = {"green": (0.25, 0.70, 0.30, 1.0)}

# The rack is where the right arm, without the waist (which the teleoperated upper body does not
# command), lowers a plate held at its rim into every slot; no part of it is in the head's default view,
# and a head turned right (yaw -1.0 to -1.2) sees it.
CABINET_CENTER = np.array([0.28, -0.60, 0.39])
CABINET_HALF = np.array([0.30, 0.20, 0.39])  # top at z = 0.78
RACK_CENTER_XY = np.array([0.28, -0.60])
RACK_FLOOR_TOP = 0.80
RACK_HALF_LENGTH = 0.18  # along x
DIVIDER_Y = (-0.08, -0.04, 0.0, 0.04, 0.08)  # relative to the rack centre: 4 slots, 3.6 cm clear
DIVIDER_HALF = (RACK_HALF_LENGTH, 0.002, 0.04)  # 8 cm tall
RACK_CENTER = np.array([*RACK_CENTER_XY, RACK_FLOOR_TOP + DIVIDER_HALF[2]])  # middle of the slots

# -- stage thresholds -----------------------------------------------------------------------------------
LIFT_HEIGHT = 0.05
UPRIGHT_COS = np.cos(np.deg2rad(30.0))
RESTING_ON_RACK = 0.015
SETTLED_SPEED = 0.1
DROPPED_Z = 0.3


class DishwasherTask(Task):
    name: ClassVar[str] = "dishwasher"
    variant: ClassVar[str] = "shelf"
    stages: ClassVar[tuple[str, ...]] = ("pickup", "handover", "insertion")

    scene_bodies = ("plate",)
    scene_sites = ("table_edge", "rack_center", *(f"rack_slot_{i}" for i in range(len(DIVIDER_Y) - 1)))

    def __init__(self, spec: RobotSpec, out_of_distribution: bool = False, ood_kind: str | None = None) -> None:
        """``out_of_distribution`` gives, per episode, a green plate or a plate position just outside
        the training range; ``ood_kind`` ("colour" or "position") fixes which, else it is drawn."""
        super().__init__(spec, out_of_distribution)
        if ood_kind not in (None, "colour", "position"):
            raise ValueError(f"ood_kind must be 'colour', 'position' or None, not {ood_kind!r}")
        self.ood_kind = ood_kind

    # -- scene --------------------------------------------------------------------------------------------

    def add_to_scene(self, scene: mujoco.MjSpec) -> None:
        wood, leg, steel, white = (0.62, 0.47, 0.32, 1), (0.3, 0.25, 0.2, 1), (0.7, 0.72, 0.75, 1), (0.92, 0.92, 0.9, 1)
        table = scene.worldbody.add_body(name="table", pos=[TABLE_EDGE_X + TABLE_DEPTH / 2, 0, 0])
        su.add_box(table, "table_top", [0, 0, TABLE_TOP_Z - TABLE_THICKNESS / 2],
                   [TABLE_DEPTH / 2, TABLE_WIDTH / 2, TABLE_THICKNESS / 2], wood, friction=TABLE_FRICTION)
        leg_z = (TABLE_TOP_Z - TABLE_THICKNESS) / 2
        for sx in (-1, 1):
            for sy in (-1, 1):
                su.add_box(table, None, [sx * (TABLE_DEPTH / 2 - 0.04), sy * (TABLE_WIDTH / 2 - 0.04), leg_z],
                           [0.025, 0.025, leg_z], leg, solid=False)

        # The plate: a free disc. Its inertia follows from the mass and shape.
        plate = scene.worldbody.add_body(name="plate", pos=[np.mean(TRAIN_X), 0.0, TABLE_TOP_Z + PLATE_HALF_HEIGHT])
        plate.add_freejoint(name="plate")
        geom = plate.add_geom(name="plate", type=su.CYLINDER, size=[PLATE_RADIUS, PLATE_HALF_HEIGHT, 0],
                              mass=PLATE_MASS, rgba=list(PALETTE["blue"]))
        geom.friction = [PLATE_FRICTION, 0.01, 0.0005]
        geom.condim = 4  # torsional friction: a plate pinched at its rim does not spin about the pinch

        # The dishwasher: the cabinet is solid (a plate dropped on it lands on it), the rack is solid
        # boxes; the door and handle are decoration.
        dishwasher = scene.worldbody.add_body(name="dishwasher", pos=list(CABINET_CENTER))
        su.add_box(dishwasher, "dishwasher_cabinet", [0, 0, 0], CABINET_HALF, white)
        su.add_box(dishwasher, None, [-CABINET_HALF[0] - 0.005, 0, 0.2], [0.005, 0.2, 0.015], steel, solid=False)
        rack = scene.worldbody.add_body(name="rack", pos=[*RACK_CENTER_XY, RACK_FLOOR_TOP])
        su.add_box(rack, "rack_floor", [0, 0, -0.01], [RACK_HALF_LENGTH + 0.015, 0.11, 0.01], steel)
        for i, y in enumerate(DIVIDER_Y):
            su.add_box(rack, f"rack_divider_{i}", [0, y, DIVIDER_HALF[2]], DIVIDER_HALF, steel)
        # End walls keep a standing plate from rolling out of its slot along x.
        for i, sx in enumerate((-1, 1)):
            su.add_box(rack, f"rack_end_{i}", [sx * (RACK_HALF_LENGTH + 0.01), 0, 0.03], [0.004, 0.11, 0.03], steel)
        rack.add_site(name="rack_center", pos=[0, 0, DIVIDER_HALF[2]], size=[0.01, 0.01, 0.01], group=4)
        # The middle of each slot, for scripted operators (published as ground truth, never detected on).
        for i, (y0, y1) in enumerate(zip(DIVIDER_Y, DIVIDER_Y[1:])):
            rack.add_site(name=f"rack_slot_{i}", pos=[0, (y0 + y1) / 2, DIVIDER_HALF[2]], size=[0.01, 0.01, 0.01],
                          group=4)
        scene.worldbody.add_site(name="table_edge", pos=[TABLE_EDGE_X, 0, TABLE_TOP_Z], size=[0.01, 0.01, 0.01],
                                 group=4)

        su.add_third_person_camera(scene, pos=[1.9, -1.5, 1.75], target=[0.35, -0.2, 0.85])

    def bind(self, model: mujoco.MjModel, data: mujoco.MjData) -> None:
        self.plate_joint = model.joint("plate").id
        self.plate_qpos = model.jnt_qposadr[self.plate_joint]
        self.plate_dof = model.jnt_dofadr[self.plate_joint]
        self.plate_body = model.body("plate").id
        self.plate_geom = model.geom("plate").id
        self.plate_geoms = frozenset([self.plate_geom])
        self.table_geom = model.geom("table_top").id
        self.hands = su.hand_geoms(model, self.spec)
        self.static = su.static_geoms(model)
        self.head_camera = model.camera("head_camera").id
        self.head_aspect = su.camera_aspect(self.spec, "head_camera")
        self._reset_progress()

    def _reset_progress(self) -> None:
        self.start_episode()
        self.pickup_hand: str | None = None
        self.overhang_m = -np.inf  # the furthest the plate's near rim got past the table edge
        self.lift_m = 0.0  # the highest the plate's lowest point got above the table top

    # -- episode ------------------------------------------------------------------------------------------

    def reset(self, model: mujoco.MjModel, data: mujoco.MjData, rng: np.random.Generator) -> dict[str, float | int | str | bool]:
        self._reset_progress()
        kind = None
        if self.out_of_distribution:
            kind = self.ood_kind or ("colour" if rng.random() < 0.5 else "position")
        if kind == "position":
            # Further in than training, or further out to one side, never both (just outside).
            if rng.random() < 0.5:
                x, y = rng.uniform(*OOD_X), rng.uniform(*TRAIN_Y)
            else:
                x, y = rng.uniform(*TRAIN_X), rng.choice([-1.0, 1.0]) * rng.uniform(*OOD_ABS_Y)
        else:
            x, y = rng.uniform(*TRAIN_X), rng.uniform(*TRAIN_Y)
        palette = OOD_COLOURS if kind == "colour" else PALETTE
        colour = list(palette)[int(rng.integers(len(palette)))]
        model.geom_rgba[self.plate_geom] = palette[colour]
        # A disc looks the same at any yaw, but its friction patch does not care either: yaw 0.
        su.set_free_pose(model, data, self.plate_joint, [x, y, TABLE_TOP_Z + PLATE_HALF_HEIGHT])
        mujoco.mj_forward(model, data)
        return {"plate_x": float(x), "plate_y": float(y), "plate_colour": colour,
                "out_of_distribution": kind is not None, "ood_kind": kind or "none"}

    # -- stage detectors ----------------------------------------------------------------------------------

    def plate_lowest_z(self, data: mujoco.MjData) -> float:
        return su.cylinder_lowest_z(data.xpos[self.plate_body], data.xmat[self.plate_body], PLATE_RADIUS, PLATE_HALF_HEIGHT)

    def plate_holding(self, data: mujoco.MjData) -> su.Holding:
        return su.holding(data, self.plate_geoms, self.hands, self.static)

    def slot_of(self, data: mujoco.MjData) -> int | None:
        """The rack slot (0 = most -y) that the plate's centre is in, if it is in one."""
        local = data.xpos[self.plate_body][:2] - RACK_CENTER_XY
        if abs(local[0]) > RACK_HALF_LENGTH:
            return None
        for k in range(len(DIVIDER_Y) - 1):
            if DIVIDER_Y[k] < local[1] < DIVIDER_Y[k + 1]:
                return k
        return None

    def _pickup(self, model, data) -> dict | None:
        held = self.plate_holding(data)
        height = self.plate_lowest_z(data) - TABLE_TOP_Z
        if height >= LIFT_HEIGHT and len(held.hands) == 1 and not held.supported:
            (hand,) = held.hands
            self.pickup_hand = hand
            return {"hand": hand, "height": round(height, 4)}
        return None

    def _handover(self, model, data) -> dict | None:
        held = self.plate_holding(data)
        for hand in self.hands:
            if hand != self.pickup_hand and held.held_by_only(hand):
                return {"from_hand": self.pickup_hand, "to_hand": hand}
        return None

    def _insertion(self, model, data) -> dict | None:
        slot = self.slot_of(data)
        if slot is None:
            return None
        normal = data.xmat[self.plate_body].reshape(3, 3)[:, 2]  # the disc's axis = its face normal
        upright = abs(normal[1]) >= UPRIGHT_COS  # the slots' normal is world y
        resting = self.plate_lowest_z(data) - RACK_FLOOR_TOP <= RESTING_ON_RACK
        speed = float(np.linalg.norm(data.qvel[self.plate_dof:self.plate_dof + 3]))
        released = not self.plate_holding(data).hands
        if upright and resting and released and speed < SETTLED_SPEED:
            return {"slot": slot, "tilt_deg": round(float(np.degrees(np.arccos(min(1.0, abs(normal[1]))))), 2)}
        return None

    def outcome(self) -> dict[str, float]:
        """How far the slide and the lift got (m): finer than the stages for a policy that fails them."""
        return {"overhang_m": float(self.overhang_m), "lift_m": float(self.lift_m)}

    def update(self, model: mujoco.MjModel, data: mujoco.MjData) -> list[StageEvent]:
        centre = data.xpos[self.plate_body]
        self.overhang_m = max(self.overhang_m, TABLE_EDGE_X - (float(centre[0]) - PLATE_RADIUS))
        self.lift_m = max(self.lift_m, self.plate_lowest_z(data) - TABLE_TOP_Z)
        dropped = data.xpos[self.plate_body][2] < DROPPED_Z
        return self.sequence_stages(model, data, (self._pickup, self._handover, self._insertion), dict,
                                    "plate on the floor" if dropped else None)

    # -- for tests and renders ----------------------------------------------------------------------------

    def rack_in_head_view(self, model: mujoco.MjModel, data: mujoco.MjData) -> bool:
        return su.in_camera_view(model, data, self.head_camera, RACK_CENTER, self.head_aspect)

"""The reach plan, as a person would do it with the right controller, watching the red disc:

1. reach: the right hand goes over the target, turned fingers-down, its lowest fingertip a drawn height
   above the disc;
2. touch: it comes down slowly until that fingertip presses on the disc's top, pushes on while it sees
   the fingertip still above it (an arm near the end of its reach stops short of where it is sent),
   and holds there.

The hand keeps its resting, thumb-up orientation, pitched down: the pinky's tip is then the lowest
point, and only the tips of the lower fingers land on the disc. The head stays where it starts, looking
down at the table: a policy trained on these episodes sees only the head camera, and the target is in
its image from the first frame. Drawn per episode (see draw_strategy): speeds, the approach height, the
hand's pitch, how deep it presses and where on the disc the fingertip lands.
"""

from __future__ import annotations

from pathlib import Path
from typing import Iterator

import mujoco
import numpy as np

from geometry.rotations import rotation_about
from robots import DEFAULT_SPEC_PATH, variant_path
from schemas.robot_spec import RobotSpec
from sim_service.tasks import reach as rc
from sim_service.tasks.scene_utils import apply_default_pose
from teleop_service.scripted.operator import ScriptedOperator

SIDE = "right"
FINGERS = ("index", "middle", "ring", "pinky")
FINGER_GRIP = 0.15  # fingers nearly straight: the hand reaches furthest
TIP_RADIUS = 0.008  # the fingertip capsules' (robots/humanoid/src/pelvis_tree.xml)
SETTLE_S = 0.3  # after a move down, before the operator judges whether the fingertip is on the disc
PUSHES = 3
PUSH_MORE = 0.003  # each push goes this much further than the gap the operator sees
HOLD_S = 1.0  # pressed this long before the plan ends (the touch ends the episode well before)
_TIPS: list[np.ndarray] = []  # computed once


def fingertips(spec: RobotSpec, spec_path: Path, grip: float) -> list[np.ndarray]:
    """Where each finger ends: the centre of its tip capsule's distal cap, in the right hand's frame (its
    end-effector site), at finger curl ``grip`` (as the controller sets the fingers from the grip, see
    wbc_service.hands). Whichever is lowest as the hand is turned comes down on the target."""
    model = mujoco.MjModel.from_xml_path(str(variant_path(spec_path, spec, "shelf")))
    data = mujoco.MjData(model)
    apply_default_pose(model, data, spec)
    for joint in spec.joints:
        if joint.name in {f"{SIDE}_{finger}" for finger in FINGERS}:
            data.qpos[model.jnt_qposadr[model.joint(joint.name).id]] = joint.lower + grip * (joint.upper - joint.lower)
    mujoco.mj_kinematics(model, data)
    site = model.site(f"{SIDE}_hand_ee").id
    site_R, site_p = data.site_xmat[site].reshape(3, 3), data.site_xpos[site]
    tips = []
    for finger in FINGERS:
        geom = model.geom(f"{SIDE}_{finger}_tip").id
        half = data.geom_xmat[geom].reshape(3, 3)[:, 2] * model.geom_size[geom][1]
        centre = data.geom_xpos[geom]
        end = max(centre + half, centre - half, key=lambda p: float(np.linalg.norm(p - site_p)))
        tips.append(site_R.T @ (end - site_p))
    return tips


def draw_strategy(rng: np.random.Generator) -> dict[str, float]:
    return {
        "speed": float(rng.uniform(0.15, 0.25)),
        "descent_speed": float(rng.uniform(0.04, 0.08)),
        "approach_height": float(rng.uniform(0.03, 0.06)),  # the fingertip above the target before coming down
        "pitch": float(rng.uniform(0.15, 0.4)),  # the hand turned fingers-down from its rest (rad)
        "press_depth": float(rng.uniform(0.004, 0.008)),  # commanded below the fingertip's touch
        "aim_dx": float(rng.uniform(-0.01, 0.01)),  # where on the disc, from its centre
        "aim_dy": float(rng.uniform(-0.01, 0.01)),
    }


def make_reach_operator(spec: RobotSpec, seed: int, strategy: dict | None = None,
                        spec_path: Path = DEFAULT_SPEC_PATH) -> ScriptedOperator:
    rng = np.random.default_rng([seed, 0x4EAC4])  # independent of the scene's own draw from the seed
    drawn = draw_strategy(rng)
    if strategy:
        drawn.update(strategy)
    if not _TIPS:
        _TIPS.extend(fingertips(spec, spec_path, FINGER_GRIP))
    return ScriptedOperator(lambda op: ReachPlan(op, drawn, _TIPS).run(), rng, drawn)


class ReachPlan:
    def __init__(self, op: ScriptedOperator, strategy: dict, tips: list[np.ndarray]) -> None:
        self.op, self.st, self.tips = op, strategy, tips
        self.hand_R = np.eye(3)  # the touching orientation, from the resting hand at the first observation

    def target_top(self) -> np.ndarray:
        """The centre of the target's top face, as the operator sees it now."""
        return self.op.obs.scene["target"][0] + [0.0, 0.0, rc.TARGET_HALF_HEIGHT]

    def lowest_tip(self, hand_R: np.ndarray) -> np.ndarray:
        """The lowest fingertip point (cap centre) of a hand turned ``hand_R``, from the hand's origin."""
        return min((hand_R @ tip for tip in self.tips), key=lambda p: p[2])

    def touch_pose(self, height: float) -> np.ndarray:
        """The hand pose (its rest orientation, pitched) that puts the lowest fingertip ``height`` above
        the target's top, over the aimed point of the disc."""
        wanted = self.target_top() + [self.st["aim_dx"], self.st["aim_dy"], TIP_RADIUS + height]
        pose = np.eye(4)
        pose[:3, :3] = self.hand_R
        pose[:3, 3] = wanted - self.lowest_tip(self.hand_R)
        return pose

    def fingertip_gap(self) -> float:
        """How far above the target's top the lowest fingertip is, where the hand is now."""
        hand = self.op.obs.hands[SIDE]
        return float(hand[2, 3] + self.lowest_tip(hand[:3, :3])[2] - TIP_RADIUS - self.target_top()[2])

    def run(self) -> Iterator[None]:
        op, st = self.op, self.st
        yield  # the first observation
        rest = op.obs.hands[SIDE]
        self.hand_R = rotation_about("y", st["pitch"]) @ rest[:3, :3]
        op.phase = "reach"
        yield from op.pause()
        yield from op.move({SIDE: self.touch_pose(st["approach_height"])}, st["speed"],
                           hands={SIDE: (FINGER_GRIP, 0.0, 0.0)})
        op.phase = "touch"
        depth = st["press_depth"]
        yield from op.move({SIDE: self.touch_pose(-depth)}, st["descent_speed"], precision=0.3)
        # Near the end of its reach the arm stops short of where it is sent: the operator sees the
        # fingertip still above the disc and pushes on by what is missing.
        for _ in range(PUSHES):
            yield from op.wait(SETTLE_S)
            gap = self.fingertip_gap()
            if gap <= 0.0:  # on the disc
                break
            depth += gap + PUSH_MORE
            yield from op.move({SIDE: self.touch_pose(-depth)}, st["descent_speed"], precision=0.3)
        yield from op.wait(HOLD_S)
        op.phase = "done"

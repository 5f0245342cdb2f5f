"""The whiteboard-wiping plan, as a person would do it with two controllers and the walking stick:

1. look: the head tracks the right hand, which goes over the eraser on the stand to the robot's right
   (the eraser comes into the head camera's view);
2. pickup: the open hand comes down over the eraser, fingers on one long side and the thumb on the
   other, closes across its width and lifts it;
3. walk: a press of the left stick switches the sticks to walking; the right stick turns the robot to
   face the whiteboard and the left stick walks it to the board (closed loop on where the robot is,
   as a person watches), a release stands it, and another press gives the thumb back;
4. wiping: the hand turns the eraser's felt to the board, presses it there and sweeps the ink in rows;
   the ink the right arm cannot reach from one spot is wiped after a side step.

Drawn per episode (see draw_strategy): how far it turns to the stand, the walking route (turn first, or
walk while turning), the sweep pattern (rows or columns), which half of the ink comes first, press depth
and speeds.

Status: steps 1 and 3 work (the head sees the eraser; the walk reaches the standing spot, closed loop
on the kinematic base), but the grasp of step 2 does not hold yet: the squeeze tilts the eraser up by
about a centimetre and it slips out as the hand lifts, so no episode gets past pickup (run_episode("wiping",
seed) of harness.py). Step 4 is written and untried for that reason.
"""

from __future__ import annotations

from pathlib import Path
from typing import Iterator

import mujoco
import numpy as np

from robots import DEFAULT_SPEC_PATH, variant_path
from schemas.robot_spec import RobotSpec
from sim_service.tasks import wiping as wp
from sim_service.tasks.scene_utils import apply_default_pose, pinch_in_hand_frame
from teleop_service.scripted.hand_model import THUMB_OPPOSED_X, GraspPoint, pinch_frame
from teleop_service.scripted.operator import ScriptedOperator

HAND = "right"  # the stand is on the robot's right
# Fingers curled 0.9 rad (their tips stay above the block) with the thumb opposed: 4 cm apart, around the
# 1.5 cm handle; then fingers 1.4 and thumb 0.8: a squeeze.
OPEN_GRIP, CLOSED_GRIP = 0.9 / 1.65, 1.4 / 1.65
THUMB_OPEN_Y, THUMB_SQUEEZE_Y = 0.0, 0.8


_GRASP: dict[str, GraspPoint] = {}


# Wiping: out of the hand (the felt) forward, thumb up.
WIPE = pinch_frame([1, 0, 0], [0, 0, 1])


def eraser_grasp(spec: RobotSpec, spec_path: Path) -> GraspPoint:
    """The point between the pre-curled index tip and the opposed thumb, in the hand frame: where the
    eraser's centre goes before the hand closes."""
    model = mujoco.MjModel.from_xml_path(str(variant_path(spec_path, spec, "free")))
    data = mujoco.MjData(model)
    apply_default_pose(model, data, spec)
    for joint, value in (("index", OPEN_GRIP * 1.65), ("middle", OPEN_GRIP * 1.65),
                         ("thumb_yaw", -2.09 * THUMB_OPPOSED_X), ("thumb_pitch", THUMB_OPEN_Y)):
        data.qpos[model.jnt_qposadr[model.joint(f"{HAND}_{joint}").id]] = value
    offset, hand_R_pinch = pinch_in_hand_frame(model, data, HAND)
    return GraspPoint(offset=offset, hand_R_pinch=hand_R_pinch)


def draw_strategy(rng: np.random.Generator) -> dict[str, str | int | float | bool]:
    return {
        "route": str(rng.choice(["turn_then_walk", "walk_while_turning"])),
        "face_stand": float(rng.uniform(0.4, 0.7)),  # how far the robot turns right to face the stand
        "pattern": str(rng.choice(["rows", "columns"])),
        "first_half": str(rng.choice(["near", "far"])),  # the board's half nearer the robot's right hand first
        # The grasp point above the handle's centre: the curling fingertips pass over the felt block.
        "grasp_height": float(rng.uniform(0.006, 0.011)),
        "press_depth": float(rng.uniform(0.008, 0.015)),  # commanded into the board
        "sweep_speed": float(rng.uniform(0.12, 0.2)),
        "speed": float(rng.uniform(0.15, 0.25)),
    }


def make_wiping_operator(spec: RobotSpec, seed: int, strategy: dict | None = None,
                         spec_path: Path = DEFAULT_SPEC_PATH) -> ScriptedOperator:
    rng = np.random.default_rng([seed, 0x3A19E])  # independent of the scene's own draw from the seed
    drawn = draw_strategy(rng)
    if strategy:
        drawn.update({k: v for k, v in strategy.items() if k in drawn})
    if HAND not in _GRASP:
        _GRASP[HAND] = eraser_grasp(spec, spec_path)
    return ScriptedOperator(lambda op: plan(op, drawn, _GRASP[HAND]), rng, drawn)


def yaw_of(world_T_base: np.ndarray) -> float:
    return float(np.arctan2(world_T_base[1, 0], world_T_base[0, 0]))


def wrap(angle: float) -> float:
    return float((angle + np.pi) % (2 * np.pi) - np.pi)


STICK_DEAD_ZONE = 0.15  # the controller ignores smaller deflections (WbcParams.walk_dead_zone)


def stick(error: float, gain: float, tolerance: float) -> float:
    """A stick deflection that closes ``error``: proportional, past the dead zone, none within tolerance."""
    if abs(error) < tolerance:
        return 0.0
    return float(np.sign(error) * min(1.0, STICK_DEAD_ZONE + 0.05 + gain * abs(error)))


def press_stick(op: ScriptedOperator, side: str) -> Iterator[None]:
    """Click a stick (the walking toggle) for two ticks."""
    state = op.arms[side].state
    state.joystick_pressed = True
    yield
    yield
    state.joystick_pressed = False
    yield


def plan(op: ScriptedOperator, st: dict, pinch: GraspPoint) -> Iterator[None]:
    speed = st["speed"]
    yield  # first observation

    def eraser() -> tuple[np.ndarray, np.ndarray]:
        """The handle's centre and the eraser's orientation (base frame)."""
        centre, quat = op.obs.scene["eraser"]
        return centre + _eraser_axis(quat, 2, flat=False) * wp.HANDLE_Z, quat

    def hand_at(point, R) -> np.ndarray:
        return pinch.hand_pose_for(np.asarray(point, float), R)

    # -- 1. turn towards the stand, look at the eraser, hand over it -----------------------------------
    op.phase = "look"
    op.press(f"head_track_{HAND}")
    yield from op.pause()
    start_yaw = yaw_of(op.obs.world_T_base)
    yield from _walk(op, lambda: (wrap(start_yaw - st["face_stand"] - yaw_of(op.obs.world_T_base)), 0.0, 0.0))
    centre, quat = eraser()
    # Thumb across the handle's width, on the side towards the robot's left.
    along = _eraser_axis(quat, 1)
    across = along if along[1] >= 0 else -along
    pick = pinch_frame([0, 0, -1], across)  # fingers down
    grasp = centre + np.array([0.0, 0.0, st["grasp_height"]])
    yield from op.move({HAND: hand_at(grasp + [0, 0, 0.12], pick)}, speed,
                       hands={HAND: (OPEN_GRIP, THUMB_OPPOSED_X, THUMB_OPEN_Y)})
    yield from op.pause()

    # -- 2. down over it, close, lift -------------------------------------------------------------------
    op.phase = "pickup"
    centre, _ = eraser()
    grasp = centre + np.array([0.0, 0.0, st["grasp_height"]])
    above = grasp + [0, 0, 0.04]
    yield from op.move({HAND: hand_at(above, pick)}, 0.12, precision=0.3)
    # A person sees where the hand really is and nudges it over the eraser before going down (the arm
    # sags and the IK gives up a centimetre or two out there).
    aim = above.copy()
    for _ in range(2):
        yield from op.wait(0.3)
        miss = above - pinch.pinch_point(op.obs.hands[HAND])
        aim += miss
        yield from op.move({HAND: hand_at(aim, pick)}, 0.05, precision=0.2)
    yield from op.move({HAND: hand_at(aim - [0, 0, 0.04], pick)}, 0.05, precision=0.2)
    yield from op.pause(0.1, 0.25)
    # Fingers to the eraser's side first, then the thumb closes the grasp against them.
    yield from op.shape_hand(HAND, CLOSED_GRIP, THUMB_OPPOSED_X, THUMB_OPEN_Y, seconds=0.5)
    yield from op.shape_hand(HAND, CLOSED_GRIP, THUMB_OPPOSED_X, THUMB_SQUEEZE_Y, seconds=0.6)
    yield from op.wait(0.3)
    yield from op.move({HAND: hand_at(aim + [0, 0, 0.08], pick)}, 0.1, precision=0.5)
    # Carried in front of the body while walking.
    carry = np.array([0.30, -0.20, 0.05])
    yield from op.move({HAND: hand_at(carry, pick)}, speed)
    yield from op.pause()

    # -- 3. walk to the board ----------------------------------------------------------------------------
    op.phase = "walk"
    yield from _walk_to_board(op, st, standing_x=_standing_x(st, first=True))

    # -- 4. wipe -------------------------------------------------------------------------------------------
    op.phase = "wiping"
    yield from op.move({HAND: hand_at([0.35, -0.12, 0.17], WIPE)}, speed)
    for half in _halves(st):
        if half != _halves(st)[0]:
            yield from _side_step(op, _standing_x(st, first=False))
        yield from _sweep(op, st, pinch, half)
    yield from op.move({HAND: hand_at([0.35, -0.12, 0.17], WIPE)}, speed)
    yield from op.wait(0.5)


def _eraser_axis(quat: np.ndarray, axis: int, flat: bool = True) -> np.ndarray:
    """One of the eraser's axes in the base frame; ``flat``: projected on the horizontal, unit length."""
    R = np.zeros(9)
    mujoco.mju_quat2Mat(R, np.asarray(quat, float))
    v = R.reshape(3, 3)[:, axis].copy()
    if flat:
        v[2] = 0.0
        v /= np.linalg.norm(v)
    return v


def _halves(st: dict) -> list[str]:
    return ["near", "far"] if st["first_half"] == "near" else ["far", "near"]


# Where the robot stands (world x) for each half of the ink: facing +y, its right hand is at world +x.
STANDING_X = {"near": 0.12, "far": -0.12}


def _standing_x(st: dict, first: bool) -> float:
    return STANDING_X[_halves(st)[0 if first else 1]]


def _walk(op: ScriptedOperator, errors, walk_while_turning: bool = True) -> Iterator[None]:
    """Walking mode until ``errors()`` — (yaw error, forward, leftward to go) — are all small; then stand
    and give the sticks back to the thumbs."""
    left, right = op.arms["left"].state, op.arms[HAND].state
    thumb = right.joystick.copy()
    right.joystick = np.zeros(2)
    yield from press_stick(op, "left")
    for _ in range(int(40 / 0.05)):
        yaw_error, forward, leftward = errors()
        if abs(yaw_error) < 0.05 and abs(forward) < 0.02 and abs(leftward) < 0.02:
            break
        walk = walk_while_turning or abs(yaw_error) < 0.3
        # Sticks: left (x right, y forward) walks, right x turns (right: clockwise).
        right.joystick = np.array([stick(-yaw_error, 2.0, 0.05), 0.0])
        left.joystick = np.array([stick(-leftward, 4.0, 0.02), stick(forward, 3.0, 0.02)]) if walk else np.zeros(2)
        yield
    left.joystick = np.zeros(2)
    right.joystick = np.zeros(2)
    yield from op.wait(0.3)
    right.joystick = thumb
    yield from press_stick(op, "left")
    yield from op.pause()


def _to_spot(op: ScriptedOperator, standing_x: float):
    """Errors to the standing spot in front of the board, facing it (+y)."""
    goal = np.array([standing_x, wp.STANDING_SPOT[1]])

    def errors() -> tuple[float, float, float]:
        world_T_base = op.obs.world_T_base
        yaw = yaw_of(world_T_base)
        offset = goal - world_T_base[:2, 3]
        c, s = np.cos(yaw), np.sin(yaw)
        return wrap(np.pi / 2 - yaw), c * offset[0] + s * offset[1], -s * offset[0] + c * offset[1]

    return errors


def _walk_to_board(op: ScriptedOperator, st: dict, standing_x: float) -> Iterator[None]:
    yield from _walk(op, _to_spot(op, standing_x), st["route"] == "walk_while_turning")


def _side_step(op: ScriptedOperator, standing_x: float) -> Iterator[None]:
    """A step sideways to the other standing spot."""
    yield from _walk(op, _to_spot(op, standing_x))


def _sweep(op: ScriptedOperator, st: dict, pinch: GraspPoint, half: str) -> Iterator[None]:
    """Press the felt on the board and sweep this half of the ink (the robot faces the board)."""
    world_T_base = op.obs.world_T_base
    base_T_world = np.linalg.inv(world_T_base)
    face_y = wp.BOARD_FACE_Y + st["press_depth"] - wp.ERASER_HALF[2]  # the eraser's centre when pressed
    standing = world_T_base[0, 3]
    # World x range this half covers, trimmed by the eraser's half length at the ink's ends.
    ink_left, ink_right = wp.INK_CENTER_XZ[0] - wp.INK_COLS * wp.INK_CELL / 2, wp.INK_CENTER_XZ[0] + wp.INK_COLS * wp.INK_CELL / 2
    length = wp.ERASER_HALF[0]
    if half == "near":
        xs = (max(ink_left + length, standing - 0.02), ink_right - length + 0.02)
    else:
        xs = (ink_left + length - 0.02, min(ink_right - length, standing + 0.02))
    bottom = wp.INK_CENTER_XZ[1] - wp.INK_ROWS * wp.INK_CELL / 2 + wp.ERASER_HALF[1] - 0.01
    top = wp.INK_CENTER_XZ[1] + wp.INK_ROWS * wp.INK_CELL / 2 - wp.ERASER_HALF[1] + 0.01
    rows = np.linspace(bottom, top, 3)

    def at(x: float, z: float, y: float) -> np.ndarray:
        point = base_T_world[:3, :3] @ np.array([x, y, z]) + base_T_world[:3, 3]
        return pinch.hand_pose_for(point, WIPE)

    off = face_y - 0.06
    if st["pattern"] == "rows":
        path = [(x, z) for i, z in enumerate(rows) for x in (xs if i % 2 == 0 else xs[::-1])]
    else:
        columns = np.linspace(xs[0], xs[1], max(2, int(np.ceil((xs[1] - xs[0]) / (2 * length - 0.02))) + 1))
        path = [(x, z) for i, x in enumerate(columns) for z in ((bottom, top) if i % 2 == 0 else (top, bottom))]
    x0, z0 = path[0]
    yield from op.move({HAND: at(x0, z0, off)}, st["speed"])
    yield from op.move({HAND: at(x0, z0, face_y)}, 0.08, precision=0.3)
    for x, z in path[1:]:
        yield from op.move({HAND: at(x, z, face_y)}, st["sweep_speed"], precision=0.3)
    x1, z1 = path[-1]
    yield from op.move({HAND: at(x1, z1, off)}, 0.1)

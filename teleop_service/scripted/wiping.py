"""The whiteboard-wiping plan, as a person would do it with two controllers and the walking stick:

1. look: the robot turns to the stand on its right (a step up to it if it is too far ahead to reach
   down to), and the head tracks the right hand, which goes beside the eraser (which comes into the
   head camera's view);
2. pickup: the fingers curl into a flat fork at the height of the gap under the handle's bar, the hand
   comes down beside the bar, slides the fork in under it (a person nudges the hand where they see it
   miss), lifts so the bar rests on the fork and carries the eraser with the fork's tips raised; it
   aims at where the bar is in the world, and if the eraser is still on the stand, it turns to it again
   and takes it again;
3. walk: a press of the left stick switches the sticks to walking; the right stick turns the robot to
   face the whiteboard and the left stick walks it to the board (closed loop on where the robot is,
   as a person watches), a release stands it, and another press gives the thumb back;
4. wiping: the hand turns to a handshake (the felt to the board), and for each third of the ink, from
   its own standing spot (side steps between, the eraser brought in with the fork's tips raised),
   presses the felt on the board and sweeps; it steers the felt from where it sees the eraser sit in
   the hand, which shifts, and aims each stroke from where the robot stands then; then it looks at the
   board and goes over the ink that is left, from the standing spot nearest to it.

Drawn per episode (see draw_strategy): how far it turns to the stand, where along the handle the fork
goes in and from how far out, the walking route (turn first, or walk while turning), the sweep pattern (up and
down, or downward only), which end of the ink comes first, press depth and speeds.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Generator, Iterator

import mujoco
import numpy as np

from geometry.rotations import pose_matrix, rotation_about, rotation_between
from robots import DEFAULT_SPEC_PATH, variant_path
from schemas.robot_spec import RobotSpec
from sim_service.tasks import wiping as wp
from sim_service.tasks.scene_utils import apply_default_pose
from teleop_service.scripted.hand_model import GraspPoint
from teleop_service.scripted.operator import DT, ScriptedOperator

HAND = "right"  # the stand is on the robot's right
# The four fingers curled into a flat fork, nearly at right angles to the palm: what slides under the
# handle's bar.
FORK_CURL = 1.35
FORK_GRIP = FORK_CURL / 1.65


@dataclass(frozen=True)
class ForkGrasp(GraspPoint):
    """The bar of the handle resting on the fork, its near face a few millimetres off the palm.
    ``hand_R_pinch`` is the eraser's frame in the hand: bar along the finger row, the eraser's top
    towards the wrist, the palm on its +y side."""

    finger_radius: float  # the fork's half thickness
    reach: float  # how far the fork's tips stand out past the bar's centre (along the eraser's -y)


_GRASP: dict[str, ForkGrasp] = {}


def fork_grasp(spec: RobotSpec, spec_path: Path, clearance: float = 0.005) -> ForkGrasp:
    """Measured on the robot's MJCF at the fork's finger shape."""
    model = mujoco.MjModel.from_xml_path(str(variant_path(spec_path, spec, "free")))
    data = mujoco.MjData(model)
    apply_default_pose(model, data, spec)
    for finger in ("index", "middle", "ring", "pinky"):
        data.qpos[model.jnt_qposadr[model.joint(f"{HAND}_{finger}").id]] = FORK_CURL
    mujoco.mj_kinematics(model, data)
    site = model.site(f"{HAND}_hand_ee").id
    world_R_site, world_p_site = data.site_xmat[site].reshape(3, 3), data.site_xpos[site]

    def in_hand(point: np.ndarray) -> np.ndarray:
        return world_R_site.T @ (point - world_p_site)

    roots, knuckles, tips = [], [], []
    for finger in ("index", "pinky"):  # the ends of the row
        root = in_hand(data.xpos[model.body(f"{HAND}_{finger}_link").id])
        geom = model.geom(f"{HAND}_{finger}_tip").id
        axis = data.geom_xmat[geom].reshape(3, 3)[:, 2] * model.geom_size[geom][1]
        ends = sorted((in_hand(data.geom_xpos[geom] + sign * axis) for sign in (-1, 1)),
                      key=lambda end: np.linalg.norm(end - root))
        roots.append(root)
        knuckles.append(ends[0])
        tips.append(ends[1])
    root, knuckle, tip = np.mean(roots, 0), np.mean(knuckles, 0), np.mean(tips, 0)
    radius = float(model.geom_size[model.body_geomadr[model.body(f"{HAND}_index_link").id]][0])
    palm = model.geom(f"{HAND}_palm").id
    palm_face = in_hand(data.geom_xpos[palm] + data.geom_xmat[palm].reshape(3, 3)[:, 1] * model.geom_size[palm][1])
    # Hand frame: x along the straight fingers (down the fork's thickness), z out of the palm (along the fork).
    bar_z = palm_face[2] + wp.HANDLE_HALF[1] + clearance
    fork_x = root[0] + (bar_z - root[2]) / (knuckle[2] - root[2]) * (knuckle[0] - root[0])
    offset = np.array([fork_x - radius - wp.HANDLE_HALF[2], root[1], bar_z])
    hand_R_eraser = np.array([[0.0, 0.0, -1.0], [1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])
    return ForkGrasp(offset=offset, hand_R_pinch=hand_R_eraser, finger_radius=radius,
                     reach=float(tip[2] + radius - bar_z))


# Wiping: the felt on the board ahead, the hand as in a handshake (fingers forward, palm to the left,
# thumb up): the bar stands upright, its upper post hanging on the index finger.
WIPE = np.array([[0.0, 0.0, -1.0], [0.0, -1.0, 0.0], [-1.0, 0.0, 0.0]])
STROKE_LIFT = 0.025  # how far the felt comes off the board between strokes
# How much each stroke's felt covers of the one before (m, of its 6 cm width): the eraser hangs turned in
# the board's plane, which narrows the band it clears.
STROKE_OVERLAP = 0.03
TURN_SECONDS = 2.5  # the turn from carrying to wiping, slow: the eraser hangs loose on the fork
# In the wiping pose the fork points to the robot's left, along a side step: a step's sway slides the
# eraser out along the fingers. For the step the fork's tips are raised this much (rad, about the
# forward axis), so that gravity holds the bar in the crook by the palm.
SIDE_STEP_TILT = 0.5


# How far ahead of the base (m) the right hand still comes down to the bar's height beside the stand:
# from further out (the robot turned far towards the stand) the arm stops 6-7 cm above it.
REACH_AHEAD = 0.36

# Carried with the fork's tips raised this much, so the bar stays against the palm while walking.
CARRY_TILT = 0.35


def draw_strategy(rng: np.random.Generator) -> dict[str, str | int | float | bool]:
    return {
        "route": str(rng.choice(["turn_then_walk", "walk_while_turning"])),
        "face_stand": float(rng.uniform(0.4, 0.7)),  # how far the robot turns right to face the stand
        "pattern": str(rng.choice(["up_and_down", "downward"])),  # the strokes' directions
        "first_side": str(rng.choice(["right", "left"])),  # which end of the ink (as the robot faces it) first
        # How the hand takes the handle: where along the bar the fork goes in (m from its centre) and
        # how far out beside the bar the slide starts.
        "grip_offset": float(rng.uniform(-0.012, 0.012)),
        "slide_start": float(rng.uniform(0.02, 0.05)),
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
        _GRASP[HAND] = fork_grasp(spec, spec_path)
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


def plan(op: ScriptedOperator, st: dict, fork: ForkGrasp) -> Iterator[None]:
    speed = st["speed"]
    yield  # first observation

    def bar() -> tuple[np.ndarray, np.ndarray]:
        """Where the fork goes in under the bar and the eraser's frame as the hand takes it (base
        frame): turned about its vertical so that its +y, the palm's side, points to the robot (the far
        side is out of the right arm's reach)."""
        centre, quat = op.obs.scene["eraser"]
        R = pose_matrix(centre, quat)[:3, :3]
        toward_robot = -centre[:2] / np.linalg.norm(centre[:2])
        if R[:2, 1] @ toward_robot < 0:
            R = R @ np.diag([-1.0, -1.0, 1.0])
        return centre + R[:, 2] * wp.HANDLE_Z + R[:, 0] * st["grip_offset"], R

    def hand_at(point, R) -> np.ndarray:
        return fork.hand_pose_for(np.asarray(point, float), R)

    # -- 1. turn towards the stand, look at the eraser; 2. take it up (looked at again after a miss) --
    op.phase = "look"
    op.press(f"head_track_{HAND}")
    yield from op.pause()
    start_yaw = yaw_of(op.obs.world_T_base)
    resting_z = _world(op, op.obs.scene["eraser"][0])[2]
    for _ in range(PICKUP_ATTEMPTS):
        yield from _face_stand(op, st, start_yaw - st["face_stand"])
        R = yield from _take_up(op, st, fork, bar)
        if _world(op, op.obs.scene["eraser"][0])[2] > resting_z + LIFTED:
            break
        op.phase = "look"
    # Carried in front of the body while walking, felt down.
    carry = np.array([0.30, -0.20, 0.05])
    yield from op.move({HAND: hand_at(carry, _yaw_only(R) @ rotation_about("x", -CARRY_TILT))}, speed)
    yield from op.pause()

    # -- 3. walk to the board ----------------------------------------------------------------------------
    op.phase = "walk"
    segments = _segments(st)
    yield from _walk_to_board(op, st, standing_x=segments[0][0])

    # -- 4. wipe -------------------------------------------------------------------------------------------
    op.phase = "turn_eraser"
    ready = np.array([0.30, -0.12, 0.17])
    yield from op.move({HAND: hand_at(ready, WIPE)}, speed, min_seconds=TURN_SECONDS)
    standing_x = segments[0][0]
    for k, (spot, xs) in enumerate(segments):
        if spot != standing_x:
            yield from _step_with_eraser(op, fork, spot, ready, speed)
            standing_x = spot
        op.phase = f"wipe_{k + 1}"
        yield from _sweep(op, st, xs)
    # A person looks at the board and goes over what is left, nearest stretch first.
    stretches = [xs for _, xs in segments]
    for spot, xs in sorted(segments, key=lambda segment: abs(segment[0] - standing_x)):
        strokes = _touch_up_strokes(_ink_left(op), xs, stretches)
        if not strokes:
            continue
        if spot != standing_x:
            yield from _step_with_eraser(op, fork, spot, ready, speed)
            standing_x = spot
        op.phase = "touch_up"
        yield from _strokes(op, st, strokes)
    yield from op.move({HAND: hand_at(ready, WIPE)}, speed)
    yield from op.wait(0.5)


def _step_with_eraser(op: ScriptedOperator, fork: ForkGrasp, standing_x: float, ready: np.ndarray,
                      speed: float) -> Iterator[None]:
    """The eraser brought in to the body, the fork's tips raised, for a side step to ``standing_x``;
    level again after it (tilted, the felt wipes a narrower band)."""
    op.phase = "side_step"
    yield from op.move({HAND: fork.hand_pose_for(ready, rotation_about("x", SIDE_STEP_TILT) @ WIPE)}, speed)
    yield from _side_step(op, standing_x)
    yield from op.move({HAND: fork.hand_pose_for(ready, WIPE)}, speed)


# A missed eraser (the fork went in beside the bar, or the legs turned the robot away) is looked at and
# taken again, this many times in all; taken, it sits this much (m) above where it rested.
PICKUP_ATTEMPTS = 3
LIFTED = 0.04


def _world(op: ScriptedOperator, base_point: np.ndarray) -> np.ndarray:
    return op.obs.world_T_base[:3, :3] @ np.asarray(base_point, float) + op.obs.world_T_base[:3, 3]


def _face_stand(op: ScriptedOperator, st: dict, heading: float) -> Iterator[None]:
    """Turn to ``heading`` (the stand in reach of the right hand) and step up to the stand if the eraser
    is too far ahead to reach down to."""
    if op.obs.base_mode == "floating":  # legs turn with a step or two of drift: held where it stood, off the stand
        yield from _walk(op, _toward(op, op.obs.world_T_base[:2, 3].copy(), heading),
                         legged_turn_stick=LEGGED_TURN_STICK)
    else:
        yield from _walk(op, lambda: (wrap(heading - yaw_of(op.obs.world_T_base)), 0.0, 0.0))
    ahead = float(op.obs.scene["eraser"][0][0]) - REACH_AHEAD
    if ahead > 0:  # too far ahead for the hand to come down beside it: a step up to the stand
        world_T_base = op.obs.world_T_base
        yield from _walk(op, _toward(op, world_T_base[:2, 3] + ahead * world_T_base[:2, 0], yaw_of(world_T_base)))


def _take_up(op: ScriptedOperator, st: dict, fork: ForkGrasp, bar) -> Generator[None, None, np.ndarray]:
    """The hand beside the eraser, down, the fork slid in under the bar, lifted. Aimed at where the bar
    is in the world, so that a robot on its legs that sways or turns while it stands does not carry the
    aim away with it; the arm's own error is nudged out in the base frame. Returns the eraser's frame
    as it was taken, in the base frame now."""
    centre, R = bar()
    centre_w, R_w = _world(op, centre), op.obs.world_T_base[:3, :3] @ R
    # The fork slides in at mid-gap, from beside the bar with its tips clear of it.
    drop = wp.HANDLE_GAP / 2 - fork.finger_radius
    standoff = fork.reach + wp.HANDLE_HALF[1] + st["slide_start"]

    def at(out: float, up: float, correction: np.ndarray = np.zeros(3)) -> np.ndarray:
        """base_T_hand now for the fork ``out`` beside the bar's centre and ``up`` above mid-gap, moved
        by ``correction`` (base frame)."""
        base_T_world = np.linalg.inv(op.obs.world_T_base)
        point = base_T_world[:3, :3] @ (centre_w + R_w[:, 1] * out + R_w[:, 2] * (up - drop)) + base_T_world[:3, 3]
        return fork.hand_pose_for(point + correction, base_T_world[:3, :3] @ R_w)

    yield from op.move({HAND: at(standoff, 0.10)}, st["speed"], hands={HAND: (FORK_GRIP, 0.0, 0.0)})  # the thumb in the palm's plane, out of the way
    yield from op.pause()
    op.phase = "pickup"
    # A person sees where the hand really is and nudges it before going in (the arm sags and the IK
    # gives up a centimetre or two out there): above the slide's start, then at it.
    correction = np.zeros(3)
    for lift in (0.03, 0.03, 0.0):
        yield from op.move({HAND: at(standoff, lift, correction)}, 0.05, precision=0.2)
        yield from op.wait(0.3)
        wanted = at(standoff, lift)
        correction = correction + (fork.pinch_point(wanted) - fork.pinch_point(op.obs.hands[HAND]))
        yield from op.move({HAND: at(standoff, lift, correction)}, 0.05, precision=0.2)
    yield from op.move({HAND: at(0.0, 0.0, correction)}, 0.05, precision=0.2)
    yield from op.pause(0.1, 0.25)
    yield from op.move({HAND: at(0.0, drop + 0.003, correction)}, 0.03, precision=0.2)
    yield from op.wait(0.2)
    yield from op.move({HAND: at(0.0, drop + 0.10, correction)}, 0.1, precision=0.5)
    return np.linalg.inv(op.obs.world_T_base)[:3, :3] @ R_w


def _yaw_only(R: np.ndarray) -> np.ndarray:
    """``R`` turned upright: the same heading, its z axis vertical."""
    x = np.array([R[0, 0], R[1, 0], 0.0])
    x /= np.linalg.norm(x)
    return np.stack([x, np.cross([0.0, 0.0, 1.0], x), [0.0, 0.0, 1.0]], axis=1)


# The right hand presses the felt well from 2 cm left of the base to 12 cm right of it (facing the
# board; measured with this operator), so the ink is wiped in thirds, each from its own standing spot.
# With the strokes past the ink's sides (OVERSHOOT) a third is 15 cm wide, so each stretch's far end
# is 13 cm out; the scripted evaluation in BENCHMARKS.md ran with that.
PRESS_REACH = (-0.02, 0.13)
SEGMENTS = 3
# How far the outermost strokes take the felt past the ink's sides: the eraser hangs turned 10-30° in the
# board's plane, and a felt steered exactly to the side leaves the corner cells.
OVERSHOOT = 0.015


def _segments(st: dict) -> list[tuple[float, tuple[float, float]]]:
    """(world x to stand at, world x range of the felt's centre) for each stretch of the ink, in the
    order the strategy wipes them. Facing the board (+y), the robot's right is world +x."""
    across = wp.ERASER_HALF[1]  # the upright felt's half width
    ink_half = wp.INK_COLS * wp.INK_CELL / 2
    edges = np.linspace(wp.INK_CENTER_XZ[0] - ink_half + across - OVERSHOOT,
                        wp.INK_CENTER_XZ[0] + ink_half - across + OVERSHOOT, SEGMENTS + 1)
    segments = [(float(lo - PRESS_REACH[0]), (float(lo), float(hi))) for lo, hi in zip(edges[:-1], edges[1:])]
    return segments[::-1] if st["first_side"] == "right" else segments


# A robot on its own legs is walked as a person walks one near furniture: at half speed, the sticks
# eased in and out (the kinematic base has acceleration limits instead). It does not creep either: a
# command of a few cm/s is within its tracking error, so the operator asks for at least a fifth of each
# speed and stops once a step would not help.
LEGGED_STICK = 0.575  # half of each walking speed past the dead zone
LEGGED_STICK_MIN = 0.32  # a fifth of each walking speed past the dead zone
LEGGED_STICK_SLEW = 1.5  # deflection per second
LEGGED_TOLERANCE = (0.08, 0.04)  # rad, m: close enough for a robot that moves in steps
LEGGED_SETTLE_S = 1.0  # standing still this long before the operator judges where the legs ended
LEGGED_RECHECKS = 2  # walks again at most this many times if they ended out of tolerance


# Turning to the stand, with nothing in hand yet, the turn stick goes all the way: on the spot the legs
# turn at a fraction of the commanded rate, and with a half stick the turn took 10-40 s.
LEGGED_TURN_STICK = 1.0


def _ease(current: np.ndarray, wanted: np.ndarray, cap: float) -> np.ndarray:
    magnitude = np.where(wanted == 0.0, 0.0, np.clip(np.abs(wanted), LEGGED_STICK_MIN, cap))
    step = LEGGED_STICK_SLEW * DT
    return current + np.clip(np.sign(wanted) * magnitude - current, -step, step)


def _walk(op: ScriptedOperator, errors, walk_while_turning: bool = True,
          legged_turn_stick: float = LEGGED_STICK) -> Iterator[None]:
    """Walking mode until ``errors()`` — (yaw error, forward, leftward to go) — are all small; then stand
    and give the sticks back to the thumbs. ``legged_turn_stick``: the most turn stick on the legs."""
    left, right = op.arms["left"].state, op.arms[HAND].state
    thumb = right.joystick.copy()
    right.joystick = np.zeros(2)
    legged = op.obs.base_mode == "floating"
    yaw_tolerance, tolerance = LEGGED_TOLERANCE if legged else (0.05, 0.02)

    def arrived(yaw_error: float, forward: float, leftward: float, slack: float = 1.0) -> bool:
        return abs(yaw_error) < yaw_tolerance and abs(forward) < slack * tolerance and abs(leftward) < slack * tolerance

    yield from press_stick(op, "left")
    for _ in range(1 + (LEGGED_RECHECKS if legged else 0)):
        for _ in range(int(40 / 0.05)):
            yaw_error, forward, leftward = errors()
            if arrived(yaw_error, forward, leftward):
                break
            walk = walk_while_turning or abs(yaw_error) < 0.3
            # Sticks: left (x right, y forward) walks, right x turns (right: clockwise).
            turn = np.array([stick(-yaw_error, 2.0, yaw_tolerance), 0.0])
            step = np.array([stick(-leftward, 4.0, tolerance), stick(forward, 3.0, tolerance)]) if walk else np.zeros(2)
            if legged:
                turn, step = _ease(right.joystick, turn, legged_turn_stick), _ease(left.joystick, step, LEGGED_STICK)
            right.joystick, left.joystick = turn, step
            yield
        left.joystick = np.zeros(2)
        right.joystick = np.zeros(2)
        yield from op.wait(0.3)
        if not legged:
            break
        # Legs end the walk at a good moment of a step's yaw rocking and settle a few degrees away:
        # looked at again once they stand still.
        yield from op.wait(LEGGED_SETTLE_S)
        if arrived(*errors(), slack=1.5):
            break
    right.joystick = thumb
    yield from press_stick(op, "left")
    yield from op.pause()


def _toward(op: ScriptedOperator, goal: np.ndarray, heading: float):
    """Errors (yaw, forward, leftward) to the world position ``goal`` (x, y), facing ``heading``."""

    def errors() -> tuple[float, float, float]:
        world_T_base = op.obs.world_T_base
        yaw = yaw_of(world_T_base)
        offset = goal - world_T_base[:2, 3]
        c, s = np.cos(yaw), np.sin(yaw)
        return wrap(heading - yaw), c * offset[0] + s * offset[1], -s * offset[0] + c * offset[1]

    return errors


def _to_spot(op: ScriptedOperator, standing_x: float):
    """Errors to the standing spot in front of the board, facing it (+y)."""
    return _toward(op, np.array([standing_x, wp.STANDING_SPOT[1]]), np.pi / 2)


def _walk_to_board(op: ScriptedOperator, st: dict, standing_x: float) -> Iterator[None]:
    yield from _walk(op, _to_spot(op, standing_x), st["route"] == "walk_while_turning")


def _side_step(op: ScriptedOperator, standing_x: float) -> Iterator[None]:
    """A step sideways to the other standing spot."""
    yield from _walk(op, _to_spot(op, standing_x))


# The felt centre's vertical travel in a stroke: its ends 1 cm past the ink's top and bottom edges.
STROKE_BOTTOM = wp.INK_CENTER_XZ[1] - wp.INK_ROWS * wp.INK_CELL / 2 + wp.ERASER_HALF[0] - 0.01
STROKE_TOP = wp.INK_CENTER_XZ[1] + wp.INK_ROWS * wp.INK_CELL / 2 - wp.ERASER_HALF[0] + 0.01
# A touch-up stroke is at least this long (m): a scrub, not a dab.
TOUCH_UP_MIN_STROKE = 0.04


def _sweep(op: ScriptedOperator, st: dict, xs: tuple[float, float]) -> Iterator[None]:
    """Wipe the ink between world x ``xs`` (of the felt's centre; the robot faces the board) in
    vertical strokes over its whole height."""
    across = wp.ERASER_HALF[1]  # the upright felt's half width
    columns = np.linspace(xs[0], xs[1], max(2, int(np.ceil((xs[1] - xs[0]) / (2 * across - STROKE_OVERLAP))) + 1))
    yield from _strokes(op, st, [(float(x), STROKE_BOTTOM, STROKE_TOP) for x in columns])


def _strokes(op: ScriptedOperator, st: dict, strokes: list[tuple[float, float, float]]) -> Iterator[None]:
    """Vertical strokes (world x, lowest and highest z of the felt's centre), along the bar, which the
    posts hold against the fingers: a stroke across would drag the eraser along the fork and off its
    tips. Between strokes the felt comes off the board. Each stroke is aimed from where the robot stands
    then: a robot on its legs sways and turns a little while it stands."""
    felt_y = wp.BOARD_FACE_Y + st["press_depth"]  # where the felt is commanded: into the board
    for i, (x, bottom, top) in enumerate(strokes):
        start, end = (top, bottom) if st["pattern"] == "downward" or i % 2 == 0 else (bottom, top)
        hand_for = _felt_steering(op)
        yield from op.move({HAND: hand_for([x, felt_y - STROKE_LIFT, start])}, st["speed"])
        hand_for = _felt_steering(op)  # looked again, close to the board
        yield from op.move({HAND: hand_for([x, felt_y, start])}, 0.08, precision=0.3)
        yield from op.move({HAND: hand_for([x, felt_y, end])}, st["sweep_speed"], precision=0.3)
        yield from op.move({HAND: hand_for([x, felt_y - STROKE_LIFT, end])}, 0.08)


def _ink_left(op: ScriptedOperator) -> np.ndarray:
    """World (x, z) of the ink cells the operator sees still on the board, (n, 2)."""
    cells = [_world(op, position) for name, (position, _) in op.obs.scene.items() if name.startswith("ink_")]
    return np.array([[cell[0], cell[2]] for cell in cells]).reshape(-1, 2)


def _touch_up_strokes(ink: np.ndarray, xs: tuple[float, float],
                      stretches: list[tuple[float, float]]) -> list[tuple[float, float, float]]:
    """Strokes (world x, lowest and highest z of the felt's centre) over the cells of ``ink`` (world x, z)
    that are nearest to the stretch ``xs`` among ``stretches`` (the felt centres' ranges): one stroke for
    each group of cells a felt's width covers, from the lowest to the highest cell of the group."""
    def gap(x: float, stretch: tuple[float, float]) -> float:
        return max(stretch[0] - x, x - stretch[1], 0.0)

    mine = ink[np.array([min(stretches, key=lambda stretch: gap(x, stretch)) == xs for x in ink[:, 0]], dtype=bool)]
    across, up = wp.ERASER_HALF[1], wp.ERASER_HALF[0]
    columns = np.round(mine[:, 0], 4)  # the cells' x, read off the board to a tenth of a millimetre
    groups: list[list[float]] = []  # the columns, by the stroke that goes over them
    for x in np.unique(columns):
        if groups and x - groups[-1][0] < 2 * across - STROKE_OVERLAP:
            groups[-1].append(x)  # within the felt's width of the group's first cell
        else:
            groups.append([x])
    strokes = []
    for group in groups:
        cells = mine[(columns >= group[0]) & (columns <= group[-1])]
        x = float(np.clip(np.mean(group), *xs))
        # The felt covers a cell while its centre is within half its height of the cell's.
        low = float(np.clip(cells[:, 1].min() + up - 0.02, STROKE_BOTTOM, STROKE_TOP))
        high = float(np.clip(cells[:, 1].max() - up + 0.02, STROKE_BOTTOM, STROKE_TOP))
        low, high = min(low, high), max(low, high)
        if high - low < TOUCH_UP_MIN_STROKE:
            middle = float(np.clip((low + high) / 2, STROKE_BOTTOM + TOUCH_UP_MIN_STROKE / 2,
                                   STROKE_TOP - TOUCH_UP_MIN_STROKE / 2))
            low, high = middle - TOUCH_UP_MIN_STROKE / 2, middle + TOUCH_UP_MIN_STROKE / 2
        strokes.append((x, low, high))
    return strokes


def _felt_steering(op: ScriptedOperator):
    """What a person does with a tool that has shifted in the hand: look at how the eraser sits in it
    now, and where the robot stands, and steer the felt rather than the hand. Returns world felt centre
    -> base_T_hand, with the felt turned flat to the board."""
    base_T_world = np.linalg.inv(op.obs.world_T_base)
    base_T_hand = op.obs.hands[HAND]
    centre, quat = op.obs.scene["eraser"]
    base_T_eraser = pose_matrix(centre, quat)
    hand_T_eraser = np.linalg.inv(base_T_hand) @ base_T_eraser
    R = base_T_eraser[:3, :3]
    facing = base_T_world[:3, :3] @ np.array([0.0, -1.0, 0.0])  # the eraser's z (its top) away from the board
    R_flat = rotation_between(R[:, 2], facing) @ R

    def hand_for(felt_world) -> np.ndarray:
        eraser = np.eye(4)
        eraser[:3, :3] = R_flat
        eraser[:3, 3] = base_T_world[:3, :3] @ np.asarray(felt_world, float) + base_T_world[:3, 3] + R_flat[:, 2] * wp.ERASER_HALF[2]
        return eraser @ np.linalg.inv(hand_T_eraser)

    return hand_for

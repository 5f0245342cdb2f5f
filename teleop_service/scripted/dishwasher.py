"""The dishwasher plan, as a person would do it with two controllers, watching the plate:

1. slide: curled fingertips press on the plate and pull it toward the body (and a plate far to the
   right toward the left hand too), stroke after stroke, until its near rim overhangs the table edge (a
   flat 1 cm disc cannot be pinched on the table). Each stroke uses a hand that reaches the press point
   and ends before the press point would leave the table (pressing on the overhang would tip the
   plate); the hand presses harder while the plate lags;
2. pickup: the left hand, turned toward the plate's centre as far as its reach needs, comes in below
   the overhanging rim, slides its fingers under it, rises to touch, squeezes the thumb down, lifts;
3. handover: the left holds the plate flat, low over the table edge, levels it (a rim-pinched plate
   droops), the right pinches its rear-right rim the same way, the left lets go and draws back;
4. insertion: the right carries it beside the rack, stands it on edge and tips it so it half hangs
   from the pinch, turns it until its face is square to the slots, carries it over the drawn slot,
   lowers it in, lets go and withdraws.

A plate that slips back onto the table is slid and taken again. The head tracks the hand that is
working (the rack is outside the initial view). Drawn per episode (see draw_strategy): which hand
starts the slide, how far it is slid, how the fingers press and pinch, where and how the hands meet at
the handover, the rack slot, speeds.
"""

from __future__ import annotations

from pathlib import Path
from typing import Iterator

import numpy as np

from geometry.rotations import quat_to_matrix, rotation_about, rotation_between
from robots import DEFAULT_SPEC_PATH
from schemas.robot_spec import RobotSpec
from sim_service.tasks import dishwasher as dw
from teleop_service.scripted.hand_model import (PINCH_GRIP, SQUEEZE_GRIP, THUMB_OPPOSED_X, THUMB_SQUEEZE_Y,
                                                Pinch, pinch_frame, pinch_geometry)
from teleop_service.scripted.operator import ScriptedOperator

BASE_Z = 0.995  # the pelvis above the world origin: the scene constants below are world heights
TABLE_Z = dw.TABLE_TOP_Z - BASE_Z
EDGE_X = dw.TABLE_EDGE_X
PLATE_TOP = TABLE_Z + 2 * dw.PLATE_HALF_HEIGHT
# Where a press with curled fingertips is comfortable: within this horizontal distance of the shoulder
# (measured with the IK at table height, fingers pitched down ~0.35 rad).
SHOULDER_XY = {"left": np.array([0.0, 0.23]), "right": np.array([0.0, -0.23])}
PRESS_REACH = 0.46
PRESS_ON_TABLE = 0.02  # a press point stays this far inside the edge
SLIDE_DONE = 0.02  # the plate centre at most this far short of where it should be (short strokes slip)
FINGERS_CLEAR = 0.02  # the pinch point this far past the table edge: the fingers pass under the rim
PRESS_CONTACT = 0.017  # the pinch point above the plate's top when the curled fingertips touch it
# Further right than this the left pinch, turned as far as it reaches, takes the rim too close to the
# table edge for its outer fingers to pass under it: the slide also brings the plate this far left.
PICK_MIN_Y = -0.13
SLIP = 0.01  # the fingers this far ahead of the plate along a stroke: they slip, press harder
PRESS_HARDER = 0.012  # at most this much deeper than the drawn press
OTHER = {"left": "right", "right": "left"}
ATTEMPTS = 2
_PINCH: dict[str, Pinch] = {}


# The right hand stands the plate on edge beside the rack, thumb on its +y face (the way that arm
# reaches there), then tips it forward so that it half hangs from the pinch at its upper rear rim.
ON_EDGE_RIGHT = pinch_frame([1, 0, 0], [0, 1, 0])
TIPPED_RIGHT = pinch_frame([1, 0, -1], [0, 1, 0])
SLOT_NORMAL = np.array([0.0, 1.0, 0.0])  # a plate stands in a slot with its face towards +-y


# The pinch point below the plate's underside on the way in (m). The pinch is 2.1-2.6 cm open (as
# rolled) between the highest fingertip (the pinky rides ~2 cm above the index) and the thumb's
# underside: this passes the fingers under the plate and the thumb over it with 2-11 mm and 5-9 mm to
# spare (tests/test_scripted_operator.py measures it over both ranges); 2.5 cm left the thumb on the rim.
FINGER_CLEARANCE = (0.016, 0.02)
PINCH_ROLL_SHARE = (0.3, 0.5)  # share of the roll that levels the curled fingers


def draw_strategy(rng: np.random.Generator) -> dict[str, str | int | float | bool]:
    return {
        "slide_hand": str(rng.choice(["left", "right"])),  # the hand a stroke uses when both reach
        "pinch_reach_y": float(rng.uniform(-0.06, -0.03)),  # the left pinch turns to reach no further right
        "overhang": float(rng.uniform(0.07, 0.09)),
        "press_pitch": float(rng.uniform(0.25, 0.4)),
        "press_depth": float(rng.uniform(0.004, 0.008)),  # commanded below the fingertips' touch
        "press_grip": float(rng.uniform(0.5, 0.6)),
        "drag_speed": float(rng.uniform(0.04, 0.07)),
        "finger_clearance": float(rng.uniform(*FINGER_CLEARANCE)),
        "pinch_depth": float(rng.uniform(0.02, 0.03)),  # how far past the rim the fingers go
        "pinch_roll": float(rng.uniform(*PINCH_ROLL_SHARE)),
        "handover_x": float(rng.uniform(0.34, 0.38)),  # the plate's centre at the handover
        "handover_y": float(rng.uniform(-0.10, -0.05)),
        "handover_z": float(rng.uniform(-0.06, -0.04)),
        "handover_left_yaw": float(rng.uniform(0.6, 0.8)),  # the left's pinch turned right (rad)
        "handover_right_yaw": float(rng.uniform(0.35, 0.5)),  # the right's turned left (rad)
        "rack_slot": int(rng.integers(len(dw.DIVIDER_Y) - 1)),
        "speed": float(rng.uniform(0.15, 0.25)),
    }


def make_dishwasher_operator(spec: RobotSpec, seed: int, strategy: dict | None = None,
                             spec_path: Path = DEFAULT_SPEC_PATH) -> ScriptedOperator:
    rng = np.random.default_rng([seed, 0x5C217])  # independent of the scene's own draw from the seed
    drawn = draw_strategy(rng)
    if strategy:
        drawn.update(strategy)
    if not _PINCH:
        _PINCH.update(pinch_geometry(spec, spec_path))
    return ScriptedOperator(lambda op: DishwasherPlan(op, drawn, _PINCH).run(), rng, drawn)


def reaches(side: str, xy: np.ndarray) -> bool:
    return float(np.linalg.norm(np.asarray(xy)[:2] - SHOULDER_XY[side])) <= PRESS_REACH


class DishwasherPlan:
    def __init__(self, op: ScriptedOperator, strategy: dict, pinch: dict[str, Pinch]) -> None:
        self.op, self.st, self.pinch = op, strategy, pinch
        self.press_R = rotation_about("y", strategy["press_pitch"])
        self.rest: dict[str, np.ndarray] = {}

    # -- what the operator sees -----------------------------------------------------------------------

    def plate(self) -> np.ndarray:
        return self.op.obs.scene["plate"][0]

    def plate_normal(self) -> np.ndarray:
        return quat_to_matrix(self.op.obs.scene["plate"][1])[:, 2]

    def at(self, side: str, point, R=np.eye(3)) -> np.ndarray:
        return self.pinch[side].hand_pose_for(np.asarray(point, float), R)

    def pinch_now(self, side: str) -> np.ndarray:
        """The commanded pinch point (where the operator is steering it)."""
        goal = self.op.arms[side].goal
        return self.pinch[side].pinch_point(goal if goal is not None else self.op.hand_target(side))

    def park(self, side: str) -> Iterator[None]:
        """Bring a hand up (relaxing the wrist to its rest orientation: kept, it can pin the arm at its
        limits), then back to where it started, out of the way, and let go of its trigger."""
        up = self.rest[side].copy()
        up[:3, 3] = self.op.arms[side].goal[:3, 3] + [-0.03, 0.0, 0.12]
        yield from self.op.move({side: up}, self.st["speed"], hands={side: (0.0, 0.0, 0.0)})
        yield from self.op.move({side: self.rest[side]}, self.st["speed"])
        self.op.release(side)

    # -- the plan -------------------------------------------------------------------------------------

    def run(self) -> Iterator[None]:
        op = self.op
        yield  # the first observation
        self.rest = {side: (op.home_hands or op.obs.hands)[side].copy() for side in ("left", "right")}
        for _ in range(ATTEMPTS):  # a plate that slips back onto the table is slid and taken again
            op.phase = "slide"
            yield from self.slide()
            op.phase = "pickup"
            yield from self.pick_up()
            if not self.held_by("left"):
                yield from self.let_go("left")
                continue
            op.phase = "handover"
            yield from self.hand_over()
            if not self.held_by("right"):
                yield from self.let_go("right")
                continue
            op.phase = "insertion"
            yield from self.insert()
            break
        op.phase = "done"

    def held_by(self, side: str) -> bool:
        """What the operator sees: the plate off the table and at that hand's pinch."""
        p = self.plate()
        near = np.linalg.norm(p - self.pinch[side].pinch_point(self.op.obs.hands[side])) < dw.PLATE_RADIUS + 0.03
        return bool(near and p[2] > TABLE_Z + 0.04)

    def let_go(self, side: str) -> Iterator[None]:
        yield from self.op.shape_hand(side, 0.0, 0.0, 0.0, seconds=0.4)
        yield from self.park(side)
        yield from self.op.pause()

    # -- 1. slide ---------------------------------------------------------------------------------------

    def stroke_for(self, side: str, centre: np.ndarray, wanted: np.ndarray) -> tuple[np.ndarray, np.ndarray] | None:
        """(press point, end point) of the longest stroke toward ``wanted`` that ``side`` can make. The
        press point lies ahead of the centre along the drag, so the plate trails behind the fingertips
        like a towed load instead of turning about them; it is as near the centre as the hand reaches,
        the whole stroke is within reach, and the press point stays on the table."""
        travel = wanted - centre
        ahead = travel / max(np.linalg.norm(travel), 1e-9)
        for lead in np.arange(0.0, dw.PLATE_RADIUS - 0.01, 0.01):
            press = centre + lead * ahead
            if reaches(side, press):
                break
        else:
            return None
        best = None
        for s in np.linspace(0.1, 1.0, 10):
            end = press + s * travel
            if end[0] < EDGE_X + PRESS_ON_TABLE or not reaches(side, end):
                break
            best = end
        return None if best is None else (press, best)

    def choose_stroke(self, centre: np.ndarray, wanted: np.ndarray) -> tuple[str, np.ndarray, np.ndarray] | None:
        """The next stroke: the drawn hand's when it is at least half as long as the other's."""
        preferred = self.st["slide_hand"]
        strokes = {side: self.stroke_for(side, centre, wanted) for side in (preferred, OTHER[preferred])}
        length = {side: 0.0 if s is None else float(np.linalg.norm(s[1] - s[0])) for side, s in strokes.items()}
        side = preferred if length[preferred] >= 0.5 * max(length.values()) else OTHER[preferred]
        return (side, *strokes[side]) if length[side] >= 0.01 else None

    def slide(self) -> Iterator[None]:
        """Pull the plate toward the body until its near rim overhangs the edge. Only a plate far to the
        right is also pulled left (diagonally: straight sideways the fingertips slip and the plate turns
        about them); elsewhere the pinch comes to the plate instead."""
        op = self.op
        inset = dw.PLATE_RADIUS - self.st["pinch_depth"]
        side_before = None
        for _ in range(8):
            centre = self.plate()[:2]
            # Far enough out that the turned pinch's fingertips pass under the rim clear of the table
            # edge, and not so far right that the left pinch cannot turn to it.
            wanted_y = max(float(centre[1]), PICK_MIN_Y)
            clear = EDGE_X - FINGERS_CLEAR + inset * np.cos(self.pinch_yaw(wanted_y))
            wanted_x = min(EDGE_X + dw.PLATE_RADIUS - self.st["overhang"], clear)
            wanted = np.array([wanted_x, wanted_y])
            if centre[0] <= min(clear, wanted_x + SLIDE_DONE) and centre[1] >= PICK_MIN_Y - SLIDE_DONE:
                break
            chosen = self.choose_stroke(centre, wanted)
            if chosen is None:
                break
            side, press, end = chosen
            if side_before is not None and side_before != side:
                yield from self.park(side_before)
            side_before = side
            yield from self.drag(side, press, end, wanted)
        if side_before is not None:  # lifted clear (a hand that ends a stroke near the body can pin its arm)
            yield from self.park(side_before)
        yield from op.pause()

    def drag(self, side: str, press: np.ndarray, end: np.ndarray, wanted: np.ndarray) -> Iterator[None]:
        op, st = self.op, self.st
        op.press(f"head_track_{side}")
        # Pressed lightly: the fingers are compliant, and a hard press bends them and shoves the plate.
        press_z = PLATE_TOP + PRESS_CONTACT - st["press_depth"]
        # Come down moving along the stroke already: curled fingertips that land still bend and shove
        # the plate forward.
        hover = press - 0.015 * (end - press) / max(float(np.linalg.norm(end - press)), 1e-9)
        yield from op.move({side: self.at(side, [*hover, PLATE_TOP + 0.05], self.press_R)}, st["speed"],
                           hands={side: (st["press_grip"], THUMB_OPPOSED_X, 0.0)})
        yield from op.move({side: self.at(side, [*hover, PLATE_TOP + 0.03], self.press_R)}, 0.08, precision=0.3)
        yield from op.move({side: self.at(side, [*press, press_z], self.press_R)}, 0.06, precision=0.3)
        yield from op.pause(0.1, 0.3)
        # Watch the plate: press harder while it lags behind the fingers (they slip), and stop when it
        # is where it should be or the hand is at the stroke's end.
        start = self.plate()[:2].copy()
        length = float(np.linalg.norm(end - press))
        direction = (end - press) / max(length, 1e-9)
        harder = [0.0]

        def goal() -> np.ndarray:
            fingers = self.pinch[side].pinch_point(self.op.obs.hands[side])[:2]
            lag = (fingers - press) @ direction - (self.plate()[:2] - start) @ direction
            if lag > SLIP:
                harder[0] = min(PRESS_HARDER, harder[0] + 0.0005)
            return self.at(side, [*end, press_z - harder[0]], self.press_R)

        def arrived() -> bool:
            centre = self.plate()[:2]
            return ((wanted - centre) @ direction <= 0.0 or (centre - start) @ direction >= length - 0.003
                    or float(np.linalg.norm(self.pinch_now(side)[:2] - end)) < 0.002)

        yield from op.track(side, goal, st["drag_speed"], arrived, timeout=2.0 * length / st["drag_speed"] + 1.0,
                            precision=0.3)
        lifted = self.pinch_now(side)
        yield from op.move({side: self.at(side, [lifted[0], lifted[1], PLATE_TOP + 0.06], self.press_R)}, 0.1)

    # -- 2. pickup --------------------------------------------------------------------------------------

    def pinch_yaw(self, plate_y: float) -> float:
        """How far the left pinch turns toward the plate's centre (about z, negative: pointing right)
        so that the rim point it takes is within the arm's reach."""
        inset = dw.PLATE_RADIUS - self.st["pinch_depth"]
        return -float(np.arcsin(np.clip((self.st["pinch_reach_y"] - plate_y) / inset, 0.0, 0.75)))

    def level_pinch(self, side: str, yaw: float) -> np.ndarray:
        """A pinch frame, thumb up, turned ``yaw`` about z, rolled (drawn share) to level the fingers."""
        return rotation_about("z", yaw) @ rotation_about("x", self.st["pinch_roll"] * self.pinch[side].level_roll)

    def pinch_rim(self, side: str, yaw: float) -> Iterator[None]:
        """Pinch a flat plate's rim (on the table or held up by the other hand) where the pinch,
        turned ``yaw``, points at the plate's centre: come in below the plate's underside, slide under
        the rim, rise to touch it, squeeze. Fingertips that meet the rim's edge would push the plate."""
        op, st = self.op, self.st
        p, n = self.plate(), self.plate_normal()
        n = n if n[2] > 0 else -n
        out = np.array([np.cos(yaw), np.sin(yaw)])
        frame = rotation_between(np.array([0.0, 0.0, 1.0]), n) @ self.level_pinch(side, yaw)  # square to the plate
        rim = p[:2] - dw.PLATE_RADIUS * out

        def at_rim(along: float, z: float) -> np.ndarray:
            return self.at(side, [*(rim + along * out), z], frame)

        # The height of the plate's mid-plane at the rim point (a held plate droops a little).
        zc = p[2] - dw.PLATE_RADIUS * (n[0] * -out[0] + n[1] * -out[1]) / n[2]
        below = zc - dw.PLATE_HALF_HEIGHT - st["finger_clearance"]
        # Down well short of the rim, then in: coming down on a slant, the thumb can catch the rim's top.
        yield from op.move({side: at_rim(-0.08, zc + 0.06)}, st["speed"], hands={side: (PINCH_GRIP, THUMB_OPPOSED_X, 0.0)})
        yield from op.move({side: at_rim(-0.08, below)}, 0.12, precision=0.2)
        yield from op.move({side: at_rim(st["pinch_depth"], below)}, 0.06, precision=0.2)
        yield from op.move({side: at_rim(st["pinch_depth"], zc - 0.002)}, 0.03, precision=0.2)
        yield from op.pause(0.1, 0.25)
        yield from op.shape_hand(side, SQUEEZE_GRIP, THUMB_OPPOSED_X, THUMB_SQUEEZE_Y, seconds=0.6)

    def align_plate(self, side: str, wanted_normal) -> Iterator[None]:
        """Turn the holding hand until the plate's face normal is ``wanted_normal`` (either way): a
        plate pinched at its rim droops and turns in the pinch, and the operator corrects by eye."""
        wanted = np.asarray(wanted_normal, float)
        for _ in range(3):
            n = self.plate_normal()
            turn = rotation_between(n if n @ wanted > 0 else -n, wanted)
            if np.arccos(np.clip((np.trace(turn) - 1) / 2, -1.0, 1.0)) < np.deg2rad(4.0):
                return
            yield from self.op.move({side: self.at(side, self.pinch_now(side), turn @ self.held_frame(side))}, 0.1,
                                    precision=0.5)
            yield from self.op.wait(0.4)

    def held_frame(self, side: str) -> np.ndarray:
        """The pinch frame the operator is steering ``side`` to now."""
        return self.op.arms[side].goal[:3, :3] @ self.pinch[side].hand_R_pinch

    def carry(self, side: str, centre, frame: np.ndarray, speed: float) -> Iterator[None]:
        """Move the held plate's centre to ``centre`` with the pinch frame ``frame``, keeping the
        plate's observed offset from the pinch (it hangs where it hangs)."""
        offset = self.plate() - self.pinch[side].pinch_point(self.op.obs.hands[side])
        held_R = self.op.arms[side].goal[:3, :3] @ self.pinch[side].hand_R_pinch
        offset = frame @ held_R.T @ offset  # the plate turns with the hand
        yield from self.op.move({side: self.at(side, np.asarray(centre) - offset, frame)}, speed, precision=0.5)

    def pick_up(self) -> Iterator[None]:
        op = self.op
        a = "left"
        op.press(f"head_track_{a}")
        p = self.plate()
        yaw = self.pinch_yaw(p[1])
        yield from self.pinch_rim(a, yaw)
        # Up and a little back (the far rim slides on the table, then leaves it), clear of the table.
        out = np.array([np.cos(yaw), np.sin(yaw), 0.0])
        lifted = self.pinch_now(a) - 0.01 * out + np.array([0.0, 0.0, 0.15])
        yield from op.move({a: self.at(a, lifted, self.level_pinch(a, yaw))}, 0.08, precision=0.5)
        yield from op.pause()

    # -- 3. handover ------------------------------------------------------------------------------------

    def hand_over(self) -> Iterator[None]:
        """Flat, low over the table edge: the left holds the plate by its rear-left rim, the right
        takes the rear-right rim, the left lets go."""
        op, st = self.op, self.st
        a, b = "left", "right"
        centre = np.array([st["handover_x"], st["handover_y"], st["handover_z"]])
        yield from self.carry(a, centre, self.level_pinch(a, -st["handover_left_yaw"]), st["speed"])
        yield from op.pause()
        yield from self.align_plate(a, [0.0, 0.0, 1.0])
        op.press(f"head_track_{b}")
        yield from self.pinch_rim(b, st["handover_right_yaw"])
        yield from op.pause()
        # The left lets go and draws back, down and out of the plate's way.
        yield from op.shape_hand(a, 0.0, 0.0, 0.0, seconds=0.5)
        held = op.arms[a].goal[:3, :3] @ self.pinch[a].hand_R_pinch
        back = self.pinch_now(a) - 0.06 * held[:, 0] + np.array([0.0, 0.0, -0.03])
        yield from op.move({a: self.at(a, back, held)}, 0.1)
        yield from self.park(a)

    # -- 4. insertion -----------------------------------------------------------------------------------

    def insert(self) -> Iterator[None]:
        """The right carries the plate toward the rack, stands it on edge there (each turn about one
        axis: turned in one go the wrist runs into its limits), lowers it into the slot, lets go."""
        op, st = self.op, self.st
        b = "right"
        op.press(f"head_track_{b}")
        slot = op.obs.scene[f"rack_slot_{st['rack_slot']}"][0]
        floor = slot[2] - dw.DIVIDER_HALF[2]
        standing = np.array([slot[0], slot[1], floor + dw.PLATE_RADIUS + 0.003])  # its centre, resting
        beside = np.array([slot[0], -0.40, 0.02])
        yield from self.carry(b, beside, self.level_pinch(b, 0.0), st["speed"])
        yield from self.carry(b, beside, ON_EDGE_RIGHT, 0.1)
        yield from self.carry(b, beside, TIPPED_RIGHT, 0.1)
        yield from op.wait(0.5)  # it settles in the pinch
        yield from self.align_plate(b, SLOT_NORMAL)
        above = standing + np.array([0.0, 0.0, 0.10])
        yield from self.carry(b, above, self.held_frame(b), st["speed"])
        yield from self.align_plate(b, SLOT_NORMAL)
        yield from self.carry(b, above, self.held_frame(b), 0.05)
        yield from self.carry(b, standing, self.held_frame(b), 0.04)
        yield from op.pause(0.3, 0.6)
        yield from op.shape_hand(b, 0.0, 0.0, 0.0, seconds=0.5)
        up = self.pinch_now(b) + np.array([-0.03, 0.0, 0.10])
        yield from op.move({b: self.at(b, up, self.held_frame(b))}, 0.1)
        yield from op.wait(1.5)

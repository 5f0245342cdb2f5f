"""The dishwasher plan, as a person would do it with two controllers:

1. slide: one hand's curled fingertips press on the plate's far half and drag it toward the robot
   until its near rim overhangs the table edge by ~7 cm (a flat 1 cm disc cannot be pinched on the table);
2. pickup: index and middle go under the overhanging rim, the thumb over it, squeeze, lift;
3. handover: carry it to the handover point; the other hand pinches the plate's side rim, the first
   lets go and withdraws;
4. insertion: the second hand turns the plate upright (rim pinched at the top), carries it over the
   chosen rack slot, lowers it in, lets go and withdraws.

The head tracks the hand that is working at each phase (the rack is outside the initial view).
Drawn per episode: which hand picks, the handover point, the rack slot, the slide's push point, speeds.

Status: steps 1 and 2 are written; the slide moves the plate toward the edge in most episodes, but the
pinch does not yet lift it (0 pickups in 12 episodes: the arm reaches only about x ≤ 0.40 m at table
height with a level hand, and a slid plate tips). Steps 3 and 4 are not written yet.
"""

from __future__ import annotations

from pathlib import Path
from typing import Iterator

import numpy as np

from robots import DEFAULT_SPEC_PATH
from schemas.robot_spec import RobotSpec
from sim_service.tasks import dishwasher as dw
from teleop_service.scripted.hand_model import (PINCH_GRIP, SQUEEZE_GRIP, THUMB_OPPOSED_X, THUMB_SQUEEZE_Y,
                                                Pinch, pinch_geometry)
from teleop_service.scripted.operator import ScriptedOperator
from wbc_service.transforms import rotation_about

BASE_Z = 0.995  # the pelvis above the world origin: the scene constants below are world heights
TABLE_Z = dw.TABLE_TOP_Z - BASE_Z
EDGE_X = dw.TABLE_EDGE_X
PLATE_TOP = TABLE_Z + 2 * dw.PLATE_HALF_HEIGHT
OTHER = {"left": "right", "right": "left"}
_PINCH: dict[str, Pinch] = {}


def draw_strategy(rng: np.random.Generator) -> dict:
    return {
        "first_hand": str(rng.choice(["left", "right"])),
        "handover_point": [float(rng.uniform(0.30, 0.36)), float(rng.uniform(-0.04, 0.04)), float(rng.uniform(0.02, 0.08))],
        "rack_slot": int(rng.integers(4)),
        "overhang": float(rng.uniform(0.065, 0.08)),
        "push_offset": float(rng.uniform(0.0, 0.02)),  # push point (pinch point) in from the near rim
        "push_pitch": float(rng.uniform(0.25, 0.4)),
        "press_height": float(rng.uniform(-0.012, -0.006)),
        "push_grip": float(rng.uniform(0.5, 0.6)),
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
    return ScriptedOperator(lambda op: plan(op, drawn, _PINCH), rng, drawn)


def plan(op: ScriptedOperator, st: dict, pinch: dict[str, Pinch]) -> Iterator[None]:
    a, b = st["first_hand"], OTHER[st["first_hand"]]
    speed = st["speed"]
    level = np.eye(3)  # pinch frame: out of the hand along +x (into the plate), thumb up
    yield  # first observation

    def plate() -> np.ndarray:
        return op.obs.scene["plate"][0]

    def at(side: str, point, R=level) -> np.ndarray:
        return pinch[side].hand_pose_for(np.asarray(point, float), R)

    # -- 1. slide the plate toward the edge --------------------------------------------------------------
    op.phase = "slide"
    op.press(f"head_track_{a}")
    yield from op.pause()
    p = plate()
    # The slide keeps the hand's natural orientation (a level pinch that far out is beyond the wrist).
    # Open fingers pointing forward and down: their tips reach past the pinch point onto the plate's
    # near half, which is all the arm reaches at table height.
    natural = rotation_about("y", st["push_pitch"])
    push = np.array([p[0] - dw.PLATE_RADIUS + st["push_offset"], p[1], 0.0])
    yield from op.move({a: at(a, [push[0], push[1], PLATE_TOP + 0.06], natural)}, speed,
                       hands={a: (st["push_grip"], THUMB_OPPOSED_X, 0.0)})
    yield from op.move({a: at(a, [push[0], push[1], PLATE_TOP + st['press_height']], natural)}, 0.08, precision=0.3)
    yield from op.pause(0.1, 0.3)
    # Drag until the near rim overhangs the edge by the drawn amount. The fingers slip a little, so
    # the operator watches the plate and drags again if it is short (at most twice more).
    for attempt in range(3):
        p = plate()
        travel = (p[0] - dw.PLATE_RADIUS) - (EDGE_X - st["overhang"])
        if travel < 0.01:
            break
        x0 = p[0] - dw.PLATE_RADIUS + st["push_offset"]
        if attempt:
            yield from op.move({a: at(a, [x0, p[1], PLATE_TOP + 0.03], natural)}, speed)
            yield from op.move({a: at(a, [x0, p[1], PLATE_TOP + st["press_height"]], natural)}, 0.08, precision=0.3)
        yield from op.move({a: at(a, [x0 - 1.1 * travel, p[1], PLATE_TOP + st["press_height"]], natural)}, 0.06,
                           precision=0.3)
        yield from op.move({a: at(a, [x0 - 1.1 * travel, p[1], PLATE_TOP + 0.04], natural)}, 0.1)
    yield from op.pause()

    # -- 2. pinch the overhanging rim and lift ------------------------------------------------------------
    op.phase = "pinch"
    op.press(f"head_track_{a}")
    p = plate()
    rim_x, y, zc = p[0] - dw.PLATE_RADIUS, p[1], p[2]
    yield from op.move({a: at(a, [rim_x - 0.10, y, zc + 0.06])}, speed, hands={a: (PINCH_GRIP, THUMB_OPPOSED_X, 0.0)})
    yield from op.move({a: at(a, [rim_x - 0.05, y, zc - 0.004])}, 0.12, precision=0.2)
    yield from op.move({a: at(a, [rim_x + 0.012, y, zc - 0.003])}, 0.06, precision=0.2)
    yield from op.pause(0.1, 0.25)
    yield from op.shape_hand(a, SQUEEZE_GRIP, THUMB_OPPOSED_X, THUMB_SQUEEZE_Y, seconds=0.6)
    op.phase = "lift"
    yield from op.move({a: at(a, [rim_x - 0.04, y, zc + 0.08])}, 0.12, precision=0.5)
    yield from op.move({a: at(a, [rim_x - 0.06, y, zc + 0.16])}, 0.12, precision=0.5)
    yield from op.wait(1.0)
    yield from op.pause()

"""The simulated tasks (sim_service/tasks): their scenes compile around the robot, reset is seeded, and
every stage detector fires on hand-built physical states (objects and joints placed through qpos,
contacts made by mj_forward / mj_step) and not on near misses. One scripted grasp runs real physics:
the left hand pinches a plate's overhanging rim, lifts it by contact and friction, and drops it.

Kept cheap (2 shared cores): a scene compiles in ~10 ms, so each test builds its own; the scripted
grasps are ~7 s of simulated time each (under a second of wall time).
"""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from geometry.rotations import yaw_quat
from robots import DEFAULT_SPEC_PATH, default_spec, variant_path
from sim_service.tasks import TASKS
from sim_service.tasks import dishwasher as dw
from sim_service.tasks import scene_utils as su
from sim_service.tasks import wiping as wp

SPEC = default_spec()
NAMES = list(SPEC.joint_names)


def build(name: str, **kwargs):
    """A task's scene as the simulator builds it: robot MJCF, task.add_to_scene, compile, bind."""
    task = TASKS[name](SPEC, **kwargs)
    scene = mujoco.MjSpec.from_file(str(variant_path(DEFAULT_SPEC_PATH, SPEC, task.variant)))
    task.add_to_scene(scene)
    model = scene.compile()
    data = mujoco.MjData(model)
    task.bind(model, data)
    return task, model, data


def new_episode(task, model, data, seed: int = 0) -> dict:
    su.apply_default_pose(model, data, SPEC)
    return task.reset(model, data, np.random.default_rng(seed))


def set_joints(model, data, values: dict[str, float]) -> None:
    for name, value in values.items():
        data.qpos[model.jnt_qposadr[model.joint(name).id]] = value


def stages_of(events) -> list[str]:
    return [e.stage if e.kind == "stage" else e.kind for e in events]


def put_in_pinch(model, data, joint: int, side: str, depth: float, into_index: float = 0.0015) -> None:
    """Place a free object (its local z along the pinch normal, local x out of the hand) between
    ``side``'s index and thumb, ``depth`` out from the pinch, pressed ``into_index`` towards the index
    so that it touches the fingertip."""
    middle, normal, out = su.pinch_frame(model, data, side)
    quat = np.zeros(4)
    mujoco.mju_mat2Quat(quat, np.stack([out, np.cross(normal, out), normal], axis=1).reshape(-1))
    su.set_free_pose(model, data, joint, middle + out * depth - normal * into_index, quat)
    mujoco.mj_forward(model, data)


PLATE_PINCH = {"index": 0.9, "middle": 0.9, "thumb_yaw": -1.818, "thumb_pitch": 0.4}  # tips 1.05 cm apart
ERASER_PINCH = {"index": 0.4, "middle": 0.4, "thumb_yaw": -1.818, "thumb_pitch": 0.4}  # 4.1 cm apart


def hand_pose(side: str, pinch: dict[str, float] | None, shoulder_pitch: float | None = None) -> dict[str, float]:
    out = {f"{side}_{k}": v for k, v in (pinch or {}).items()}
    if shoulder_pitch is not None:
        out[f"{side}_shoulder_pitch"] = shoulder_pitch
    return out


# ---------------------------------------------------------------------------------------------------
# scenes


def test_registry():
    assert set(TASKS) == {"dishwasher", "wiping", "reach"}
    assert TASKS["dishwasher"].variant == "shelf" and TASKS["dishwasher"].stages == ("pickup", "handover", "insertion")
    assert TASKS["wiping"].variant == "free" and TASKS["wiping"].stages == ("move_head", "pickup", "walk", "wiping")


@pytest.mark.parametrize("name", ["dishwasher", "wiping"])
def test_scene_compiles_and_default_pose_applies(name):
    task, model, data = build(name)
    assert model.opt.timestep == 0.002
    assert model.neq == 0, "no welds or equality constraints: objects move by contact only"
    assert model.camera("third_person").id >= 0
    # The home keyframe still applies: MuJoCo pads it with the added free bodies' initial poses.
    mujoco.mj_resetDataKeyframe(model, data, model.key("home").id)
    mujoco.mj_forward(model, data)
    from_key = data.qpos.copy()
    for j in SPEC.joints:
        assert data.qpos[model.jnt_qposadr[model.joint(j.name).id]] == pytest.approx(j.default)
        assert data.ctrl[model.actuator(j.name).id] == pytest.approx(j.default)
    # apply_default_pose does the same by joint name, without relying on the keyframe's length.
    data.qpos[:] = 0.3
    su.apply_default_pose(model, data, SPEC)
    np.testing.assert_allclose(data.qpos, from_key)
    np.testing.assert_allclose(data.ctrl, model.key_ctrl[model.key("home").id])


@pytest.mark.parametrize("name", ["dishwasher", "wiping"])
def test_scene_at_rest_is_cheap_and_still(name):
    """Held at its default pose for 1 s, the robot touches no prop and the object stays put, with only a
    handful of contacts to solve."""
    task, model, data = build(name)
    new_episode(task, model, data, seed=3)
    obj = model.body("plate" if name == "dishwasher" else "eraser").id
    start = data.xpos[obj].copy()
    events = []
    for step in range(500):
        mujoco.mj_step(model, data)
        if step % 5 == 4:
            events += task.update(model, data)
    assert events == []
    np.testing.assert_allclose(data.xpos[obj], start, atol=0.003)
    robot = set().union(*su.hand_geoms(model, SPEC).values())
    robot |= {g for g in range(model.ngeom) if model.geom_bodyid[g] in _robot_bodies(model)}
    props = su.static_geoms(model) - {model.geom("floor").id} - robot
    pairs = {tuple(sorted((int(a), int(b)))) for a, b in data.contact.geom[: data.ncon]}
    assert not any((a in robot and b in props) or (b in robot and a in props) for a, b in pairs)
    assert data.ncon <= (4 if name == "dishwasher" else 16)


def _robot_bodies(model) -> set[int]:
    pelvis = model.body("pelvis").id
    out = set()
    for body in range(model.nbody):
        b = body
        while b not in (0, pelvis):
            b = model.body_parentid[b]
        if b == pelvis:
            out.add(body)
    return out


# ---------------------------------------------------------------------------------------------------
# reset


def test_dishwasher_reset_is_seeded():
    task, model, data = build("dishwasher")
    a = new_episode(task, model, data, seed=7)
    qpos_a = data.qpos.copy()
    b = new_episode(task, model, data, seed=7)
    assert a == b
    np.testing.assert_array_equal(data.qpos, qpos_a)
    draws = [new_episode(task, model, data, seed=s) for s in range(40)]
    assert len({(d["plate_x"], d["plate_y"]) for d in draws}) == 40
    assert {d["plate_colour"] for d in draws} == set(dw.PALETTE)
    for d in draws:
        assert dw.TRAIN_X[0] <= d["plate_x"] <= dw.TRAIN_X[1] and dw.TRAIN_Y[0] <= d["plate_y"] <= dw.TRAIN_Y[1]
        assert not d["out_of_distribution"]
    # The plate lies flat on the table, fully on it: its near rim 2-8 cm inside the edge.
    new_episode(task, model, data, seed=1)
    plate = model.body("plate").id
    assert data.xpos[plate][2] == pytest.approx(dw.TABLE_TOP_Z + dw.PLATE_HALF_HEIGHT)
    rim = data.xpos[plate][0] - dw.PLATE_RADIUS
    assert 0.02 - 1e-9 <= rim - dw.TABLE_EDGE_X <= 0.08 + 1e-9
    np.testing.assert_allclose(model.geom_rgba[model.geom("plate").id], dw.PALETTE[new_episode(task, model, data, 1)["plate_colour"]])


def test_dishwasher_out_of_distribution():
    task, model, data = build("dishwasher", out_of_distribution=True, ood_kind="colour")
    for seed in range(5):
        info = new_episode(task, model, data, seed)
        assert info["plate_colour"] == "green" and info["ood_kind"] == "colour"
        np.testing.assert_allclose(model.geom_rgba[model.geom("plate").id], dw.OOD_COLOURS["green"])
    task, model, data = build("dishwasher", out_of_distribution=True, ood_kind="position")
    for seed in range(20):
        info = new_episode(task, model, data, seed)
        x, y = info["plate_x"], info["plate_y"]
        inside = dw.TRAIN_X[0] <= x <= dw.TRAIN_X[1] and dw.TRAIN_Y[0] <= y <= dw.TRAIN_Y[1]
        assert not inside and info["plate_colour"] in dw.PALETTE
        # Just outside: within 6 cm of the training box, and still wholly on the table.
        assert x <= dw.TRAIN_X[1] + 0.05 and abs(y) <= dw.TRAIN_Y[1] + 0.06
        assert abs(y) + dw.PLATE_RADIUS < dw.TABLE_WIDTH / 2
    task, model, data = build("dishwasher", out_of_distribution=True)
    assert {new_episode(task, model, data, s)["ood_kind"] for s in range(20)} == {"colour", "position"}


def test_wiping_reset_is_seeded_and_moves_the_base():
    task, model, data = build("wiping")
    a = new_episode(task, model, data, seed=5)
    qpos_a = data.qpos.copy()
    assert new_episode(task, model, data, seed=5) == a
    np.testing.assert_array_equal(data.qpos, qpos_a)
    draws = [new_episode(task, model, data, s) for s in range(20)]
    assert len({(d["base_dx"], d["base_yaw"], d["eraser_dx"]) for d in draws}) == 20
    for d in draws:
        assert abs(d["base_dx"]) <= wp.BASE_XY and abs(d["base_dy"]) <= wp.BASE_XY and abs(d["base_yaw"]) <= wp.BASE_YAW
        assert abs(d["eraser_dx"]) <= wp.ERASER_DX and abs(d["eraser_yaw"]) <= wp.ERASER_YAW
    # The base went where the draw says (free joint qpos), at the default pose's height.
    info = new_episode(task, model, data, seed=2)
    base = model.jnt_qposadr[su.robot_free_joint(model, SPEC)]
    assert data.qpos[base:base + 3] == pytest.approx([info["base_dx"], info["base_dy"], 0.9852])
    assert 2 * np.arctan2(data.qpos[base + 6], data.qpos[base + 3]) == pytest.approx(info["base_yaw"])
    task, model, data = build("wiping", out_of_distribution=True)
    for s in range(5):
        assert wp.OOD_ERASER_DX[0] <= abs(new_episode(task, model, data, s)["eraser_dx"]) <= wp.OOD_ERASER_DX[1]


# ---------------------------------------------------------------------------------------------------
# cameras


def test_rack_is_outside_the_head_view_until_the_head_turns():
    task, model, data = build("dishwasher")
    new_episode(task, model, data)
    cam = model.camera("head_camera").id
    corners = [dw.RACK_CENTER + np.array([sx * dw.RACK_HALF_LENGTH, sy * 0.11, sz * dw.DIVIDER_HALF[2]])
               for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)]
    assert not task.rack_in_head_view(model, data)
    assert not any(su.in_camera_view(model, data, cam, c) for c in corners), "no part of the rack in view"
    # The table is ahead, in view; the plate near its edge lies just below the image until the head
    # tilts down (as it does when it tracks a hand).
    assert su.in_camera_view(model, data, cam, [dw.TABLE_EDGE_X + 0.45, 0, dw.TABLE_TOP_Z])
    set_joints(model, data, {"head_pitch": 0.7})
    mujoco.mj_forward(model, data)
    assert su.in_camera_view(model, data, cam, data.xpos[task.plate_body])
    assert not task.rack_in_head_view(model, data)
    yaw = SPEC.joints[NAMES.index("head_yaw")]
    for turned in (-1.0, -1.2):
        assert yaw.lower <= turned
        set_joints(model, data, {"head_yaw": turned})
        mujoco.mj_forward(model, data)
        assert task.rack_in_head_view(model, data), f"rack centre not in view at head_yaw {turned}"
    set_joints(model, data, {"head_yaw": 1.0})  # the wrong way
    mujoco.mj_forward(model, data)
    assert not task.rack_in_head_view(model, data)


def test_eraser_is_outside_the_initial_head_view():
    task, model, data = build("wiping")
    for seed in range(10):
        new_episode(task, model, data, seed)
        assert not task.eraser_in_head_view(model, data), f"seed {seed}"
        assert task.update(model, data) == []
    set_joints(model, data, {"head_yaw": -1.0, "head_pitch": 0.6})
    mujoco.mj_forward(model, data)
    assert task.eraser_in_head_view(model, data)


@pytest.mark.parametrize("name", ["dishwasher", "wiping"])
def test_third_person_camera_sees_the_scene(name):
    task, model, data = build(name)
    new_episode(task, model, data)
    cam = model.camera("third_person").id
    aspect = 4 / 3
    head = data.site_xpos[model.site("head_camera_site").id]
    feet = [data.xpos[model.body(f).id] for f in ("left_foot", "right_foot")]
    if name == "dishwasher":
        points = [data.xpos[task.plate_body], dw.RACK_CENTER, [dw.TABLE_EDGE_X + dw.TABLE_DEPTH, 0, dw.TABLE_TOP_Z]]
    else:
        points = [data.xpos[task.eraser_body], [*wp.STANDING_SPOT, 0], [wp.BOARD_CENTER_XZ[0], wp.BOARD_FACE_Y, wp.BOARD_CENTER_XZ[1]],
                  *[[sx * 0.24, wp.BOARD_FACE_Y, wp.INK_CENTER_XZ[1] + sz * 0.12] for sx in (-1, 1) for sz in (-1, 1)]]
    for p in [head, *feet, *points]:
        assert su.in_camera_view(model, data, cam, p, aspect, margin=0.05), p


def test_camera_projection():
    task, model, data = build("dishwasher")
    new_episode(task, model, data)
    cam = model.camera("head_camera").id
    ahead = data.cam_xpos[cam] - 2.0 * data.cam_xmat[cam].reshape(3, 3)[:, 2]
    assert su.project_to_camera(model, data, cam, ahead) == pytest.approx((0.0, 0.0, 2.0))
    behind = data.cam_xpos[cam] + data.cam_xmat[cam].reshape(3, 3)[:, 2]
    assert not su.in_camera_view(model, data, cam, behind)
    # fovy 70 deg: a point 34 deg above the axis is in, 36 deg is out.
    up = data.cam_xmat[cam].reshape(3, 3)[:, 1]
    forward = -data.cam_xmat[cam].reshape(3, 3)[:, 2]
    for deg, inside in ((34, True), (36, False)):
        p = data.cam_xpos[cam] + forward + up * np.tan(np.deg2rad(deg))
        assert su.in_camera_view(model, data, cam, p) == inside


def test_hand_geoms_are_the_hand_subtrees():
    task, model, data = build("dishwasher")
    hands = su.hand_geoms(model, SPEC)
    assert set(hands) == {"left_hand", "right_hand"}
    for side in ("left", "right"):
        geoms = hands[f"{side}_hand"]
        named = {model.geom(g).name for g in geoms}
        assert {f"{side}_palm", f"{side}_index_tip", f"{side}_thumb_tip", f"{side}_pinky_tip"} <= named
        assert len(geoms) == 12  # palm, 4 fingers x 2, thumb 3
        bodies = {model.body(model.geom_bodyid[g]).name for g in geoms}
        assert all(b.startswith(side) for b in bodies) and f"{side}_forearm" not in bodies
    assert not hands["left_hand"] & hands["right_hand"]


# ---------------------------------------------------------------------------------------------------
# dishwasher stages on hand-built states


def test_dishwasher_stages_in_order():
    task, model, data = build("dishwasher")
    new_episode(task, model, data)
    plate = task.plate_joint
    assert task.update(model, data) == []  # lying on the table

    # Held in the left hand's pinch at the default arm pose: the plate also cuts into the table, so it
    # is supported, and it is not 5 cm up: no pickup.
    set_joints(model, data, hand_pose("left", PLATE_PINCH))
    put_in_pinch(model, data, plate, "left", depth=0.11)
    held = task.plate_holding(data)
    assert held.hands == {"left_hand"} and held.supported
    assert task.update(model, data) == []

    # The arm raised: the plate touches the left fingertips only, 13 cm above the table: pickup.
    set_joints(model, data, hand_pose("left", PLATE_PINCH, shoulder_pitch=-0.6))
    put_in_pinch(model, data, plate, "left", depth=0.11)
    assert task.plate_lowest_z(data) - dw.TABLE_TOP_Z > 0.05
    events = task.update(model, data)
    assert stages_of(events) == ["pickup"] and events[0].detail["hand"] == "left_hand"
    assert task.update(model, data) == []  # once

    # Still in the hand that picked it up: not a handover.
    put_in_pinch(model, data, plate, "left", depth=0.11)
    assert task.update(model, data) == []
    # In the right hand's pinch (the left hand back at its default pose, open): handover.
    su.apply_default_pose(model, data, SPEC)
    set_joints(model, data, hand_pose("right", PLATE_PINCH, shoulder_pitch=-0.6))
    put_in_pinch(model, data, plate, "right", depth=0.11)
    events = task.update(model, data)
    assert stages_of(events) == ["handover"]
    assert (events[0].detail["from_hand"], events[0].detail["to_hand"]) == ("left_hand", "right_hand")

    # Lying flat on top of the rack's dividers: not in a slot.
    su.apply_default_pose(model, data, SPEC)
    su.set_free_pose(model, data, plate, [*dw.RACK_CENTER_XY, dw.RACK_FLOOR_TOP + 2 * dw.DIVIDER_HALF[2] + 0.006])
    settle(task, model, data, 0.3)
    assert task.update(model, data) == []
    # Standing in slot 1, leaning on a divider, released and settled: insertion, then success.
    stand_in_slot(model, data, task, slot=1, tilt=0.15)
    events = settle(task, model, data, 0.5)
    assert stages_of(events) == ["insertion", "success"]
    assert events[0].detail["slot"] == 1 and 5 < events[0].detail["tilt_deg"] < 30
    assert task.update(model, data) == []


def stand_in_slot(model, data, task, slot: int, tilt: float = 0.0) -> None:
    y = dw.RACK_CENTER_XY[1] + (dw.DIVIDER_Y[slot] + dw.DIVIDER_Y[slot + 1]) / 2
    # The disc's axis along world y (upright, face to the slot's dividers), tilted about x by `tilt`.
    angle = np.pi / 2 + tilt
    quat = np.array([np.cos(angle / 2), np.sin(angle / 2), 0.0, 0.0])
    su.set_free_pose(model, data, task.plate_joint, [dw.RACK_CENTER_XY[0], y, dw.RACK_FLOOR_TOP + dw.PLATE_RADIUS + 0.003], quat)
    mujoco.mj_forward(model, data)


def settle(task, model, data, seconds: float) -> list:
    events = []
    for step in range(int(round(seconds / model.opt.timestep))):
        mujoco.mj_step(model, data)
        if step % 5 == 4:
            events += task.update(model, data)
    return events


def test_insertion_needs_the_earlier_stages_and_a_release():
    task, model, data = build("dishwasher")
    new_episode(task, model, data)
    stand_in_slot(model, data, task, slot=2)
    assert settle(task, model, data, 0.5) == []  # never picked up: stages come in order
    assert task.slot_of(data) == 2
    assert task._insertion(model, data) is not None  # the state itself would count
    # The right hand pinching its rim (arm placed by IK): the same plate is not released.
    set_joints(model, data, hand_pose("right", PLATE_PINCH))
    offset, site_R_pinch = su.pinch_in_hand_frame(model, data, "right")
    into_plate = np.array([np.sin(0.9), 0.0, -np.cos(0.9)])  # from the rim, 0.9 rad off the top, to the centre
    rim = data.xpos[task.plate_body] - into_plate * (dw.PLATE_RADIUS - 0.01)
    thumb_side = np.array([0.0, 1.0, 0.0])
    target_R = np.stack([into_plate, np.cross(thumb_side, into_plate), thumb_side], axis=1)
    arm_q = ik_pinch(model, data.qpos.copy(), "right", offset, site_R_pinch, rim, target_R)
    set_joints(model, data, dict(zip([j.name for j in SPEC.joints if j.group == "right_arm"], arm_q)))
    mujoco.mj_forward(model, data)
    assert task.plate_holding(data).hands == {"right_hand"} and task.slot_of(data) == 2
    assert task._insertion(model, data) is None


def test_plate_on_the_floor_is_a_failure():
    task, model, data = build("dishwasher")
    new_episode(task, model, data)
    su.set_free_pose(model, data, task.plate_joint, [0.6, 0.6, 0.2])
    events = settle(task, model, data, 0.4)
    assert [e.kind for e in events] == ["failure"]
    assert task.update(model, data) == []


# ---------------------------------------------------------------------------------------------------
# wiping: stages and ink


def press(task, model, data, x: float, z: float, force: float = 5.0, gap: float = 0.0, yaw: float = 0.0,
          events: list | None = None) -> int:
    """Hold the eraser felt-first against the board's face at (x, z) and push it with ``force`` for
    40 ms (xfrc_applied, test-only); returns the cells cleared (and appends the task's events to
    ``events``). ``gap`` > 0 holds it off the face."""
    # Local -z (the felt) towards +y (the board); local x along the board's x, rotated by `yaw` in-plane.
    quat = np.zeros(4)
    mujoco.mju_mulQuat(quat, np.array([np.cos(np.pi / 4), np.sin(np.pi / 4), 0, 0]), np.array([np.cos(yaw / 2), 0, 0, np.sin(yaw / 2)]))
    su.set_free_pose(model, data, task.eraser_joint, [x, wp.BOARD_FACE_Y - wp.ERASER_HALF[2] - gap, z], quat)
    before = int(task.cleared.sum())
    body = task.eraser_body
    for step in range(20):
        # Pushed into the board and held up against gravity; a held-off eraser is held in place.
        data.xfrc_applied[body] = [0, force if gap == 0 else 0, wp.ERASER_MASS * 9.81, 0, 0, 0]
        if gap:
            su.set_free_pose(model, data, task.eraser_joint, [x, wp.BOARD_FACE_Y - wp.ERASER_HALF[2] - gap, z], quat)
        mujoco.mj_step(model, data)
        if step % 5 == 4:
            new = task.update(model, data)
            if events is not None:
                events += new
    data.xfrc_applied[body] = 0
    return int(task.cleared.sum()) - before


def test_ink_clears_where_the_eraser_presses_and_nowhere_else():
    task, model, data = build("wiping")
    new_episode(task, model, data)
    cells = task.cells
    x0, z0 = wp.INK_CENTER_XZ  # a cell corner (12 x 6 cells)
    # Held 1 cm off the board: nothing.
    assert press(task, model, data, x0, z0, gap=0.01) == 0
    # Touching it with less than 1 N: nothing (a light touch leaves the ink).
    assert press(task, model, data, x0, z0, force=0.2) == 0
    # Pressed flat outside the ink region: a contact, but no cell.
    assert press(task, model, data, 0.35, 1.45) == 0
    # Pressed flat with its centre on a cell corner: the 15 x 6 cm face covers 4 x 2 cell centres.
    assert press(task, model, data, x0, z0) == 8
    expected = (np.abs(cells[:, 0] - x0) < 0.075) & (np.abs(cells[:, 1] - z0) < 0.03)
    np.testing.assert_array_equal(task.cleared, expected)
    alpha = model.geom_rgba[task.ink_geoms, 3]
    assert (alpha[expected] == 0).all() and (alpha[~expected] == 1).all()
    # What an operator sees: the cells left, at their centres on the board's face.
    marks = task.scene_marks(model, data)
    assert len(marks) == len(cells) - 8 and not any(f"ink_{k}" in marks for k in np.flatnonzero(expected))
    k = int(np.flatnonzero(~expected)[0])
    np.testing.assert_allclose(marks[f"ink_{k}"][0], [cells[k, 0], wp.BOARD_FACE_Y, cells[k, 1]])
    # Rotated 90 degrees in the board's plane it covers 2 x 4 cells, 4 of them new.
    assert press(task, model, data, x0, z0, yaw=np.pi / 2) == 4
    # A new episode brings the ink back.
    new_episode(task, model, data)
    assert not task.cleared.any() and (model.geom_rgba[task.ink_geoms, 3] == 1).all()


def test_wiping_stages_in_order():
    task, model, data = build("wiping")
    new_episode(task, model, data, seed=4)
    assert task.update(model, data) == []
    # Eraser in the right hand, lifted, while the head looks up and away: pickup cannot come before move_head.
    set_joints(model, data, {**hand_pose("right", ERASER_PINCH), "head_pitch": -0.4, "head_yaw": 1.0})
    put_in_pinch(model, data, task.eraser_joint, "right", depth=0.04)
    assert task.eraser_lowest_z(data) - wp.STAND_TOP_Z > 0.03
    assert task.update(model, data) == []
    # Back on the stand, the head turned to it: move_head.
    new_episode(task, model, data, seed=4)
    set_joints(model, data, {"head_yaw": -1.0, "head_pitch": 0.6})
    mujoco.mj_forward(model, data)
    assert stages_of(task.update(model, data)) == ["move_head"]
    # Lifted 1 cm off the stand by the hand: not yet a pickup.
    set_joints(model, data, hand_pose("right", ERASER_PINCH))
    mujoco.mj_forward(model, data)
    eraser_pos = data.xpos[task.eraser_body].copy()
    su.set_free_pose(model, data, task.eraser_joint, eraser_pos + [0, 0, 0.01], data.xquat[task.eraser_body].copy())
    mujoco.mj_forward(model, data)
    assert task.update(model, data) == []
    # In the right hand's pinch, clear of the stand: pickup.
    put_in_pinch(model, data, task.eraser_joint, "right", depth=0.04)
    events = task.update(model, data)
    assert stages_of(events) == ["pickup"] and events[0].detail["hand"] == "right_hand"
    # Base 0.3 m from the standing spot: no; at 0.2 m, facing the board: walk.
    base = model.jnt_qposadr[task.base_joint]
    for offset, expect in ((0.30, []), (0.20, ["walk"])):
        data.qpos[base:base + 2] = wp.STANDING_SPOT + [offset, 0]
        data.qpos[base + 3:base + 7] = yaw_quat(np.pi / 2)
        mujoco.mj_forward(model, data)
        assert stages_of(task.update(model, data)) == expect
    # Wiping: presses over a grid of cell corners clear the region; the stage fires at 80 %.
    events = []
    cx, cz = wp.INK_CENTER_XZ
    for z in (cz - 0.08, cz, cz + 0.08):  # cell corners
        for x in (cx - 0.16, cx, cx + 0.16):
            press(task, model, data, x, z, events=events)
            if events:
                break
        if events:
            break
    assert stages_of(events) == ["wiping", "success"]
    assert task.cleared_fraction >= 0.8 and events[0].detail["cleared"] >= 0.8
    assert task.outcome() == {"cleared": task.cleared_fraction}


def test_eraser_on_the_floor_is_a_failure():
    task, model, data = build("wiping")
    new_episode(task, model, data)
    su.set_free_pose(model, data, task.eraser_joint, [-0.6, -0.8, 0.1])  # behind the robot: out of view
    events = settle(task, model, data, 0.2)
    assert [e.kind for e in events] == ["failure"]
    assert events[0].detail["reason"] == "eraser on the floor"


def test_a_fallen_robot_is_a_wiping_failure():
    task, model, data = build("wiping")
    new_episode(task, model, data)
    adr = model.jnt_qposadr[task.base_joint]
    data.qpos[adr + 2] = 0.3  # the pelvis near the ground: a robot lying down
    data.qpos[adr + 3:adr + 7] = [np.cos(np.pi / 4), 0.0, np.sin(np.pi / 4), 0.0]
    mujoco.mj_forward(model, data)
    events = task.update(model, data)
    assert [(e.kind, e.detail["reason"]) for e in events] == [("failure", "robot fell")]
    assert task.update(model, data) == []  # reported once


def test_patch_geometry():
    square = su.convex_hull_2d(np.array([[0, 0], [1, 0], [1, 1], [0, 1], [0.5, 0.5]]))
    assert len(square) == 4
    d = su.distance_to_polygon(np.array([[0.5, 0.5], [1.5, 0.5], [2, 2]]), square)
    np.testing.assert_allclose(d, [0, 0.5, np.sqrt(2)])
    segment = su.convex_hull_2d(np.array([[0, 0], [1, 0]]))
    np.testing.assert_allclose(su.distance_to_polygon(np.array([[0.5, 0.2], [2, 0]]), segment), [0.2, 1.0])


# ---------------------------------------------------------------------------------------------------
# a scripted grasp with real physics: pinch the plate's overhanging rim, lift it, drop it


def ik_pinch(model, qpos, side: str, offset, site_R_pinch, target_pos, target_R, iters: int = 200,
             strict: bool = True) -> np.ndarray:
    """Damped least squares on the arm's 7 joints (mj_jac) that puts the pinch point (``offset`` in the
    hand site's frame) at ``target_pos`` and the pinch frame (``site_R_pinch`` in the site's frame) at
    ``target_R``. Returns the arm's joint positions (the closest it got, unless ``strict``)."""
    data = mujoco.MjData(model)
    data.qpos[:] = qpos
    site = model.site(f"{side}_hand_ee").id
    arm = [j for j in SPEC.joints if j.group == f"{side}_arm"]
    qadr = np.array([model.jnt_qposadr[model.joint(j.name).id] for j in arm])
    dadr = np.array([model.jnt_dofadr[model.joint(j.name).id] for j in arm])
    lower, upper = np.array([j.lower for j in arm]), np.array([j.upper for j in arm])
    site_R_target = target_R @ site_R_pinch.T
    for _ in range(iters):
        mujoco.mj_kinematics(model, data)
        mujoco.mj_comPos(model, data)
        R = data.site_xmat[site].reshape(3, 3)
        point = data.site_xpos[site] + R @ offset
        quat, rot_err = np.zeros(4), np.zeros(3)
        mujoco.mju_mat2Quat(quat, (site_R_target @ R.T).reshape(-1))
        mujoco.mju_quat2Vel(rot_err, quat, 1.0)
        err = np.concatenate([target_pos - point, 0.3 * rot_err])  # 0.3 m per rad
        jacp, jacr = np.zeros((3, model.nv)), np.zeros((3, model.nv))
        mujoco.mj_jac(model, data, jacp, jacr, point, model.site_bodyid[site])
        J = np.vstack([jacp[:, dadr], 0.3 * jacr[:, dadr]])
        data.qpos[qadr] = np.clip(data.qpos[qadr] + J.T @ np.linalg.solve(J @ J.T + 1e-4 * np.eye(6), err), lower, upper)
    assert not strict or np.linalg.norm(err[:3]) < 2e-3, f"IK target {target_pos} out of reach"
    return data.qpos[qadr].copy()


def gravity_compensated_targets(model, qpos, side: str, arm_q) -> np.ndarray:
    """Position targets that hold the arm at ``arm_q`` against gravity: a position actuator settles
    where kp·(target − q) balances the bias force, so target = q + bias / kp."""
    data = mujoco.MjData(model)
    data.qpos[:] = qpos
    arm = [j for j in SPEC.joints if j.group == f"{side}_arm"]
    qadr = np.array([model.jnt_qposadr[model.joint(j.name).id] for j in arm])
    dadr = np.array([model.jnt_dofadr[model.joint(j.name).id] for j in arm])
    data.qpos[qadr] = arm_q
    mujoco.mj_forward(model, data)
    return np.clip(arm_q + data.qfrc_bias[dadr] / np.array([j.kp for j in arm]),
                   [j.lower for j in arm], [j.upper for j in arm])


def scripted_plate_grasp(overhang: float):
    """Put the plate so that its near rim overhangs the table edge by ``overhang`` (in front of the left
    hand), then drive the left arm and fingers through position targets only: over the rim, down in
    front of it, forward so the curled index and middle go under the rim with the thumb open above,
    close (thumb down on top, fingers up from below), lift up and back, hold, open. Returns the task,
    model, data, the task's events and a log, per control tick, of (phase, time, the plate's lowest
    point above the table, plate z, its Holding, whether the left hand touches the table)."""
    task, model, data = build("dishwasher")
    new_episode(task, model, data)
    y = 0.20
    centre = np.array([dw.TABLE_EDGE_X + dw.PLATE_RADIUS - overhang, y, dw.TABLE_TOP_Z + dw.PLATE_HALF_HEIGHT])
    su.set_free_pose(model, data, task.plate_joint, centre)  # set-up only: from here on, physics moves it
    mujoco.mj_forward(model, data)

    # The pinch in the hand site's frame (fingers at the plate pinch).
    probe = mujoco.MjData(model)
    probe.qpos[:] = data.qpos
    set_joints(model, probe, hand_pose("left", PLATE_PINCH))
    offset, site_R_pinch = su.pinch_in_hand_frame(model, probe, "left")
    # The pinch frame wanted: out of the hand = +x (into the plate), normal = +z (thumb on top).
    level = np.eye(3)
    rim_x, z = centre[0] - dw.PLATE_RADIUS, centre[2]
    waypoints = {"hover": [rim_x - 0.12, y, z + 0.15], "below": [rim_x - 0.05, y, z - 0.004],
                 "under": [rim_x + 0.012, y, z - 0.003], "up": [rim_x - 0.04, y, z + 0.08],
                 "away": [rim_x - 0.10, y + 0.02, z + 0.30]}
    arm_targets, q = {}, data.qpos.copy()
    arm_idx = SPEC.indices(["left_arm"])
    for name, target in waypoints.items():
        # Only the approach under the rim needs precision; above the table a level pinch runs into the
        # wrist's roll and pitch limits, and the arm goes as near as they allow.
        arm_q = ik_pinch(model, q, "left", offset, site_R_pinch, np.array(target), level,
                         strict=name in ("below", "under"))
        q = q.copy()
        q[[model.jnt_qposadr[model.joint(NAMES[i]).id] for i in arm_idx]] = arm_q
        arm_targets[name] = gravity_compensated_targets(model, q, "left", arm_q)

    home = data.ctrl.copy()
    open_thumb = {"left_index": 0.9, "left_middle": 0.9, "left_thumb_yaw": -1.818, "left_thumb_pitch": 0.0}
    squeeze = {"left_index": 1.3, "left_middle": 1.3, "left_thumb_yaw": -1.818, "left_thumb_pitch": 0.8}  # 0.4 past contact
    release = {f"left_{f}": 0.0 for f in ("index", "middle", "ring", "pinky", "thumb_yaw", "thumb_pitch")}

    def ctrl(arm: str, fingers: dict) -> np.ndarray:
        c = home.copy()
        c[arm_idx] = arm_targets[arm]
        for joint, value in fingers.items():
            c[NAMES.index(joint)] = value
        return c

    phases = [("hover", 1.0, ctrl("hover", {})), ("shape", 0.5, ctrl("hover", open_thumb)),
              ("below", 0.8, ctrl("below", open_thumb)), ("under", 1.0, ctrl("under", open_thumb)),
              ("close", 0.6, ctrl("under", squeeze)), ("up", 1.0, ctrl("up", squeeze)),
              ("away", 1.2, ctrl("away", squeeze)), ("hold", 0.5, ctrl("away", squeeze)),
              ("open", 0.3, ctrl("away", release)), ("fall", 0.5, ctrl("away", release))]
    left_hand, table = su.hand_geoms(model, SPEC)["left_hand"], {model.geom("table_top").id}
    log, events, previous = [], [], home
    for phase, seconds, goal in phases:
        steps = int(round(seconds / model.opt.timestep))
        for step in range(steps):
            s = (step + 1) / steps
            data.ctrl[:] = previous + (goal - previous) * s * s * (3 - 2 * s)  # smooth ramp to the goal
            mujoco.mj_step(model, data)
            if step % 5 == 4:  # a 10 ms control tick
                events += task.update(model, data)
                log.append((phase, data.time, task.plate_lowest_z(data) - dw.TABLE_TOP_Z,
                            float(data.xpos[task.plate_body][2]), task.plate_holding(data),
                            su.touching(data, left_hand, table)))
        previous = goal
    return task, model, data, log, events


def test_scripted_grasp_lifts_the_plate_by_its_rim_and_drops_it():
    task, model, data, log, events = scripted_plate_grasp(overhang=0.07)
    assert model.neq == 0
    # Picked up; once dropped it ends on the floor, which the task reports as a failure.
    assert stages_of(events) == ["pickup", "failure"] and events[0].detail["hand"] == "left_hand"
    hold = [entry for entry in log if entry[0] == "hold"]
    # Held in the air by the left hand alone, its lowest point well above the table.
    assert all(entry[4].held_by_only("left_hand") for entry in hold)
    assert min(entry[2] for entry in hold) > 0.10
    held_z = hold[-1][3]
    # Opened: it leaves the hand and falls.
    after = [entry for entry in log if entry[0] == "fall"]
    assert not after[-1][4].hands
    assert after[-1][3] < held_z - 0.10
    assert events[1].detail["sim_time"] > hold[-1][1]


def test_scripted_grasp_cannot_lift_a_plate_lying_wholly_on_the_table():
    """The same motion on a plate whose rim is 3 cm inside the table edge: the fingers meet the table
    edge instead of the plate's underside, and nothing is picked up."""
    task, model, data, log, events = scripted_plate_grasp(overhang=-0.03)
    assert events == []
    assert any(entry[5] for entry in log if entry[0] == "under"), "the fingers are stopped by the table"
    assert max(entry[2] for entry in log) < 0.05
    assert data.xpos[task.plate_body][2] == pytest.approx(dw.TABLE_TOP_Z + dw.PLATE_HALF_HEIGHT, abs=0.003)
